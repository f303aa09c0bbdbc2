#!/usr/bin/env bash
# Issue 35, item 4: dm's HalfCheetah collapse (tier 1's dm-1 and dm-2). One run of dm at
# tier 1's settings but 150,000 steps, from code-dm-cause/ (commit e5ff59f: the TD target's
# context at s' is z' of the next window). Usage: ./run_dm_cause.sh SEED [EXTRA FLAGS...]
set -uo pipefail
cd "$(dirname "$0")"
seed=${1:?seed}; shift
export TORCH_EXTENSIONS_DIR="$PWD/torch_extensions"
if grep -q AuthenticAMD /proc/cpuinfo; then
    [ -f libmkl_amd.so ] || { echo 'int mkl_serv_intel_cpu_true(void) { return 1; }' > mkl_amd.c
        gcc -shared -fPIC -O2 -o libmkl_amd.so mkl_amd.c; }
    export LD_PRELOAD="$PWD/libmkl_amd.so"
fi
tag=${TAG:-next}
out=dm-cause/dm-$tag-$seed
if [ -f "$out/checkpoint.pt" ]; then
    exec code-dm-cause/.venv/bin/escp train --resume "$out"
fi
exec code-dm-cause/.venv/bin/escp train --suite halfcheetah-gravity --algo dm --seed "$seed" \
    --total-steps 150000 --precision fp32 "$@" --out "$out"
