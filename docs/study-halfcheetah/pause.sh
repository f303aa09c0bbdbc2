#!/usr/bin/env bash
# Before a session ends (amendments 5 and 6): pause the study by SIGTERM and wait until it is
# down. Each running run checkpoints where it stands (run_tier1.sh resumes it); a watcher
# (finish_one.sh, evaluate_tier1.sh) and an evaluation in progress stop, and are started again
# by the next session: an evaluation writes eval.json only when it ends.
#   docs/study-halfcheetah/pause.sh
set -uo pipefail
watchers=$(pgrep -f "finish_one.sh|evaluate_tier1.sh|chain[0-9]*.sh")
evals=$(pgrep -f "(eval-code|code-tier1b[a-z-]*)/.venv/bin/escp (eval|export)")
# the sweeps, and single runs trained beside them (issue 35's dm runs: run_dm_cause.sh)
sweeps=$(pgrep -f "escp sweep --suites halfcheetah-gravity|code[a-z0-9-]*/.venv/bin/escp train")
# shellcheck disable=SC2086  # lists of pids
[ -n "$watchers$evals" ] && kill -TERM $watchers $evals 2>/dev/null
# shellcheck disable=SC2086
[ -n "$sweeps" ] && kill -TERM $sweeps 2>/dev/null  # a sweep passes it on to its runs
pattern="escp sweep --suites halfcheetah-gravity|code[a-z0-9-]*/.venv/bin/escp|eval-code/.venv/bin/escp"
for _ in $(seq 120); do
    pgrep -f "$pattern" > /dev/null || {
        echo "paused"; exit 0; }
    sleep 1
done
echo "still running after 120 s:" >&2
pgrep -af "$pattern" >&2
exit 1
