#!/usr/bin/env bash
# Tier 1b of the HalfCheetah study (docs/study-halfcheetah.md, amendment 9): the paper-form `osi`
# and `dm` (a GRU over the whole episode; OSI's target as the authors'; the TD target's context
# at s' from the next window). Lives in the study's folder beside `code-tier1b-baselines/` (a
# clone of the project at the commit in COMMIT-tier1b-baselines, with its own .venv). Run it
# again to resume: the sweep skips finished runs and resumes the others from their checkpoints.
# finish_one.sh (with CODE=code-tier1b-baselines TIER=tier1b) evaluates each when it ends.
#   ./run_tier1b_baselines.sh osi 0 1    # osi seed 0, one worker
# THREADS=2: one run alone on both cores (amendment 10); unset: the count its folder was
# started with, or 1.
# On an AMD CPU, MKL's AVX2 kernels through libmkl_amd.so (amendment 5, docs/speed.md).
set -uo pipefail
cd "$(dirname "$0")"
export TORCH_EXTENSIONS_DIR="$PWD/torch_extensions-tier1b-baselines"
algos=${1:?usage: run_tier1b_baselines.sh "osi dm" "0 1 2" WORKERS}
seeds=${2:-0 1 2}
workers=${3:-1}
# shellcheck source=threads.sh
source ./threads.sh
# shellcheck disable=SC2086  # the list is meant to split
threads=$(run_threads "${algos%% *}" $seeds)
if grep -q AuthenticAMD /proc/cpuinfo; then
    [ -f libmkl_amd.so ] || { echo 'int mkl_serv_intel_cpu_true(void) { return 1; }' > mkl_amd.c
        gcc -shared -fPIC -O2 -o libmkl_amd.so mkl_amd.c; }
    export LD_PRELOAD="$PWD/libmkl_amd.so"
fi
# shellcheck disable=SC2086  # the lists are meant to split
code-tier1b-baselines/.venv/bin/escp sweep --suites halfcheetah-gravity --algos $algos \
    --seeds $seeds --total-steps 300000 --precision fp32 --out tier1b --workers "$workers" \
    --threads "$threads"
