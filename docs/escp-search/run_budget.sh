#!/usr/bin/env bash
# Issue 16, part 3: the budget candidate (--total-steps 50000, one change from the
# gridworld-diagonal preset) beside the preset itself (25,000 steps) on this machine (its CPU
# has no bf16 units: both train in fp32), seed by seed, one run at a time, one thread, from the
# clone in code/ (commit in COMMIT). Run it again to resume: the sweep skips finished runs.
set -uo pipefail
cd "$(dirname "$0")"
export TORCH_EXTENSIONS_DIR="$PWD/torch_extensions"
for seed in 0 1 2; do
  code/.venv/bin/escp sweep --suites gridworld-diagonal --algos escp --seeds $seed --workers 1 \
      --out runs/preset/s$seed || exit $?
  code/.venv/bin/escp sweep --suites gridworld-diagonal --algos escp --seeds $seed --workers 1 \
      --out runs/budget-50k/s$seed --total-steps 50000 || exit $?
done
