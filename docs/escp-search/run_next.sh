#!/usr/bin/env bash
# Issue 16, part 3, after run_budget.sh: the lead candidate (--encoder.lr 0.001) on this
# machine in fp32, seeds 0-2 on gridworld-diagonal (beside the preset's fp32 rerun of
# run_budget.sh), then the preset and the candidate on the full gridworld's seen winds. One run
# at a time, one thread, from the clone in code/ (commit in COMMIT). Run it again to resume.
set -uo pipefail
cd "$(dirname "$0")"
export TORCH_EXTENSIONS_DIR="$PWD/torch_extensions"
for seed in 0 1 2; do
  code/.venv/bin/escp sweep --suites gridworld-diagonal --algos escp --seeds $seed --workers 1 \
      --out runs/lr-1e-3/s$seed --encoder.lr 0.001 || exit $?
done
for seed in 0 1 2; do
  code/.venv/bin/escp sweep --suites gridworld --algos escp --seeds $seed --workers 1 \
      --out runs/full-preset/s$seed || exit $?
  code/.venv/bin/escp sweep --suites gridworld --algos escp --seeds $seed --workers 1 \
      --out runs/full-lr-1e-3/s$seed --encoder.lr 0.001 || exit $?
done
