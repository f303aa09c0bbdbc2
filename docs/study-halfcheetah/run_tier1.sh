#!/usr/bin/env bash
# Tier 1 of the HalfCheetah study (docs/study-halfcheetah.md, amendment 2): the training. Lives
# in the study's folder beside `code/` (a clone of the project at the commit in COMMIT, with
# its own .venv). Run it again to resume: the sweep skips finished runs and resumes the others
# from their checkpoints. evaluate_tier1.sh, beside it, evaluates each run once it finishes.
set -uo pipefail
cd "$(dirname "$0")"
export TORCH_EXTENSIONS_DIR="$PWD/torch_extensions"  # this clone's kernel build, not main's
code/.venv/bin/escp sweep --suites halfcheetah-gravity --algos escp sac oracle osi dm \
    --seeds 0 1 2 --total-steps 300000 --precision fp32 --out tier1 --workers 2
