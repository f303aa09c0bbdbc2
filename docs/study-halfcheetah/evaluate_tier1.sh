#!/usr/bin/env bash
# The study's final evaluation, beside the training (run_tier1.sh): every 5 minutes, each
# finished run of tier1/ not yet evaluated is evaluated on the three settings and the paper's
# OOD split (`escp eval RUN --paper-ood`, which rewrites eval.json) and its policy exported
# (policy.pt). It uses `eval-code/`, a clone at the
# commit in EVAL_COMMIT (evaluation code may be newer than the training's; the report names
# both). It ends once every run is evaluated or has failed (a failed evaluation leaves
# RUN/eval-failed and is not retried until that file is removed); `--once`: one pass.
set -uo pipefail
cd "$(dirname "$0")"
export TORCH_EXTENSIONS_DIR="$PWD/torch_extensions-eval"
ESCP=eval-code/.venv/bin/escp
RUNS=15
while true; do
    settled=0  # runs evaluated and exported, or that failed (training or their evaluation)
    for run in tier1/halfcheetah-gravity-*; do
        if grep -q '"failed"' "$run/status.json" 2>/dev/null || [ -f "$run/eval-failed" ]; then
            settled=$((settled + 1))
            continue
        fi
        grep -q '"finished"' "$run/status.json" 2>/dev/null || continue
        if ! grep -q '"task_rewards"' "$run/eval.json" || ! grep -q '"ood_paper_changing"' "$run/eval.json"; then
            echo "$(date -u +%H:%M) evaluating $run"
            $ESCP eval "$run" --paper-ood > "$run/final-eval.txt" 2>&1
            rc=$?
            if [ "$rc" -ge 128 ]; then  # stopped by a signal (a pause): end, retry next time
                echo "eval of $run stopped by a signal; run this script again"; exit "$rc"
            elif grep -q "is in use by process" "$run/final-eval.txt"; then
                continue  # another process holds the run: try again on the next pass
            elif [ "$rc" -ne 0 ]; then
                echo "eval of $run failed (see $run/final-eval.txt); rm $run/eval-failed to retry"
                touch "$run/eval-failed"
                continue
            fi
        fi
        if [ ! -f "$run/policy.pt" ] && ! $ESCP export "$run" --out "$run/policy.pt"; then
            echo "export of $run failed; rm $run/eval-failed to retry"
            touch "$run/eval-failed"
            continue
        fi
        settled=$((settled + 1))
    done
    [ "$settled" -ge "$RUNS" ] || [ "${1:-}" = "--once" ] && break
    sleep 300
done
