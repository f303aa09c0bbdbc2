#!/usr/bin/env bash
# The study's final evaluation, beside the training (run_tier1.sh): every 5 minutes, each
# finished run of tier1/ not yet evaluated is evaluated on the three settings and the paper's
# OOD split (`escp eval RUN --paper-ood`, which rewrites eval.json) and its policy exported
# (policy.pt); it ends once every run of the tier is. It uses `eval-code/`, a clone at the
# commit in EVAL_COMMIT (evaluation code may be newer than the training's; the report names
# both). `--once`: one pass, then end.
set -uo pipefail
cd "$(dirname "$0")"
export TORCH_EXTENSIONS_DIR="$PWD/torch_extensions-eval"
ESCP=eval-code/.venv/bin/escp
RUNS=15
while true; do
    done_runs=0
    for run in tier1/halfcheetah-gravity-*; do
        grep -q '"finished"' "$run/status.json" 2>/dev/null || continue
        if ! grep -q '"task_rewards"' "$run/eval.json" || ! grep -q '"ood_paper_changing"' "$run/eval.json"; then
            echo "$(date -u +%H:%M) evaluating $run"
            $ESCP eval "$run" --paper-ood > "$run/final-eval.txt" 2>&1 || { echo "eval of $run failed"; continue; }
        fi
        [ -f "$run/policy.pt" ] || $ESCP export "$run" --out "$run/policy.pt" || continue
        done_runs=$((done_runs + 1))
    done
    [ "$done_runs" -ge "$RUNS" ] || [ "${1:-}" = "--once" ] && break
    sleep 300
done
