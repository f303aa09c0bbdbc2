#!/usr/bin/env bash
# One run of tier1/ from its end to its saved record (amendment 5's sessions, which start only
# the runs they can finish): wait until it has finished training, evaluate it with the paper's
# OOD split too and export its policy at once (as evaluate_tier1.sh does, one run per process,
# with eval-code/), then copy every saved-ready run into the main checkout's records with
# save_records.sh. Lives in the study's folder beside run_tier1.sh.
#   (setsid nohup ./finish_one.sh halfcheetah-gravity-escp-1 > finish-escp-1.log 2>&1 &)
# Tier 1b (amendment 8): its runs, evaluated by its own clone, saved into runs-tier1b/:
#   TIER=tier1b CODE=code-tier1b ./finish_one.sh halfcheetah-gravity-escp-0
set -uo pipefail
cd "$(dirname "$0")"
tier=${TIER:-tier1}
code=${CODE:-eval-code}
export TORCH_EXTENSIONS_DIR="$PWD/torch_extensions-$code"
run=$tier/${1:?usage: finish_one.sh RUN_NAME (a folder of $tier/)}
records=${RECORDS:-/work/main/docs/study-halfcheetah/save_records.sh}
into=${INTO:-runs}
[ "$tier" = tier1b ] && into=${INTO:-runs-tier1b}
ESCP=$code/.venv/bin/escp
until grep -q '"finished"' "$run/status.json" 2>/dev/null; do sleep 20; done
echo "$(date -u +%H:%M:%S) evaluating $run"
$ESCP eval "$run" --paper-ood > "$run/final-eval.txt" 2>&1 || { echo "eval failed"; exit 1; }
$ESCP export "$run" --out "$run/policy.pt" || { echo "export failed"; exit 1; }
echo "$(date -u +%H:%M:%S) evaluated and exported $run"
"$records" "$PWD/$tier" "$into"
