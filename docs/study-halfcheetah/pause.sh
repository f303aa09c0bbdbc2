#!/usr/bin/env bash
# Before a session ends (amendments 5 and 6): pause the study by SIGTERM and wait until it is
# down. Each running run checkpoints where it stands (run_tier1.sh resumes it); a watcher
# (finish_one.sh, evaluate_tier1.sh) and an evaluation in progress stop, and are started again
# by the next session: an evaluation writes eval.json only when it ends.
#   docs/study-halfcheetah/pause.sh
set -uo pipefail
watchers=$(pgrep -f "finish_one.sh|evaluate_tier1.sh|chain.sh")
evals=$(pgrep -f "eval-code/.venv/bin/escp (eval|export)")
sweeps=$(pgrep -f "escp sweep --suites halfcheetah-gravity")
# shellcheck disable=SC2086  # lists of pids
[ -n "$watchers$evals" ] && kill -TERM $watchers $evals 2>/dev/null
# shellcheck disable=SC2086
[ -n "$sweeps" ] && kill -TERM $sweeps 2>/dev/null  # a sweep passes it on to its runs
for _ in $(seq 120); do
    pgrep -f "escp sweep --suites halfcheetah-gravity|eval-code/.venv/bin/escp" > /dev/null || {
        echo "paused"; exit 0; }
    sleep 1
done
echo "still running after 120 s:" >&2
pgrep -af "escp sweep --suites halfcheetah-gravity|eval-code/.venv/bin/escp" >&2
exit 1
