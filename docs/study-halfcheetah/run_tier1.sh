#!/usr/bin/env bash
# Tier 1 of the HalfCheetah study (docs/study-halfcheetah.md, amendment 2). Lives in the study's
# folder beside `code/` (a clone of the project at the commit in COMMIT, with its own .venv).
# Run it again to resume: the sweep skips finished runs and resumes the others from their
# checkpoints; each finished run is then evaluated on the paper's OOD split once and its final
# policy exported (policy.pt), which is what save_records.sh copies into the repository.
set -uo pipefail
cd "$(dirname "$0")"
export TORCH_EXTENSIONS_DIR="$PWD/torch_extensions"  # this clone's kernel build, not main's
ESCP=code/.venv/bin/escp
$ESCP sweep --suites halfcheetah-gravity --algos escp sac oracle osi dm --seeds 0 1 2 \
    --total-steps 300000 --precision fp32 --out tier1 --workers 2
for run in tier1/halfcheetah-gravity-*; do
    grep -q '"finished"' "$run/status.json" 2>/dev/null || continue
    grep -q '"ood_paper_changing"' "$run/eval.json" || $ESCP eval "$run" --paper-ood || continue
    [ -f "$run/policy.pt" ] || $ESCP export "$run" --out "$run/policy.pt"
done
