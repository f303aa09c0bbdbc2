#!/usr/bin/env bash
# Tier 1 of the HalfCheetah study (docs/study-halfcheetah.md, amendments 2 and 5): the training.
# Lives in the study's folder beside `code/` (a clone of the project at the commit in COMMIT,
# with its own .venv). Run it again to resume: the sweep skips finished runs and resumes the
# others from their checkpoints. evaluate_tier1.sh, beside it, evaluates each run once it ends.
#   ./run_tier1.sh                  # every run of the tier, in the sweep's order
#   ./run_tier1.sh "escp osi" "1"   # only these entries and seeds (amendment 5: a session
#                                   # starts the runs it can finish)
#   ./run_tier1.sh dm 1 & ./run_tier1.sh "oracle sac" "1 2" 1   # a GRU run beside plain ones
# Amendment 5: on an AMD CPU, MKL's AVX2 kernels through libmkl_amd.so (docs/speed.md).
set -uo pipefail
cd "$(dirname "$0")"
export TORCH_EXTENSIONS_DIR="$PWD/torch_extensions"  # this clone's kernel build, not main's
algos=${1:-escp sac oracle osi dm}
seeds=${2:-0 1 2}
workers=${3:-2}
if grep -q AuthenticAMD /proc/cpuinfo; then
    [ -f libmkl_amd.so ] || { echo 'int mkl_serv_intel_cpu_true(void) { return 1; }' > mkl_amd.c
        gcc -shared -fPIC -O2 -o libmkl_amd.so mkl_amd.c; }
    export LD_PRELOAD="$PWD/libmkl_amd.so"
fi
# shellcheck disable=SC2086  # the lists are meant to split
code/.venv/bin/escp sweep --suites halfcheetah-gravity --algos $algos \
    --seeds $seeds --total-steps 300000 --precision fp32 --out tier1 --workers "$workers"
