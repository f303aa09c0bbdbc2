#!/usr/bin/env bash
# Tier 1b of the HalfCheetah study (docs/study-halfcheetah.md, amendment 8): the training of
# `escp` in the authors' gravity configuration. Lives in the study's folder beside
# `code-tier1b/` (a clone of the project at the commit in COMMIT-tier1b, with its own .venv).
# Run it again to resume: the sweep skips finished runs and resumes the others from their
# checkpoints. finish_one.sh (with CODE=code-tier1b TIER=tier1b) evaluates each when it ends.
#   ./run_tier1b.sh 0 1      # seed 0, one worker
#   ./run_tier1b.sh "0 1" 2  # seeds 0 and 1 side by side
# THREADS=2: one run alone on both cores (amendment 10); unset: the count its folder was
# started with, or 1.
# On an AMD CPU, MKL's AVX2 kernels through libmkl_amd.so (amendment 5, docs/speed.md).
set -uo pipefail
cd "$(dirname "$0")"
export TORCH_EXTENSIONS_DIR="$PWD/torch_extensions-tier1b"
seeds=${1:-0 1 2}
workers=${2:-2}
# shellcheck source=threads.sh
source ./threads.sh
# shellcheck disable=SC2086  # the list is meant to split
threads=$(run_threads escp $seeds)
if grep -q AuthenticAMD /proc/cpuinfo; then
    [ -f libmkl_amd.so ] || { echo 'int mkl_serv_intel_cpu_true(void) { return 1; }' > mkl_amd.c
        gcc -shared -fPIC -O2 -o libmkl_amd.so mkl_amd.c; }
    export LD_PRELOAD="$PWD/libmkl_amd.so"
fi
# shellcheck disable=SC2086  # the list is meant to split
code-tier1b/.venv/bin/escp sweep --suites halfcheetah-gravity --algos escp \
    --seeds $seeds --total-steps 300000 --precision fp32 --objective.variant authors \
    --out tier1b --workers "$workers" --threads "$threads"
