#!/usr/bin/env bash
# One `escp sweep` from a clone of this repository at one commit, in a folder outside git, whose
# finished runs' records (config.json, status.json, metrics.csv, eval.json: what `escp report`
# reads; never the checkpoint) are copied into RECORDS as each finishes, to be committed: a lost
# machine costs only the runs in progress, and on a new one the records are copied back and
# the sweep skips them as finished. SIGTERM pauses it: each run checkpoints, and the same
# command resumes it.
#
#   docs/recorded_sweep.sh WORK RECORDS COMMIT WORKERS NAME SWEEP-ARGS...
#
# WORK gets code/ (the clone, with its .venv), NAME/ (the sweep's --out) and COMMIT; COMMIT ""
# takes the one WORK/COMMIT names, else this checkout's HEAD. Used by docs/report-example/
# sweep.sh and docs/paper-baselines/sweep.sh.
set -euo pipefail
work=${1:?usage: recorded_sweep.sh WORK RECORDS COMMIT WORKERS NAME SWEEP-ARGS...}
records=${2:?records folder}
commit=${3}
workers=${4:-2}
name=${5:?the name of the sweep folder in WORK}
shift 5
checkout="$(cd "$(dirname "$0")/.." && pwd)"
mkdir -p "$work" "$records"
commit=${commit:-$(cat "$work/COMMIT" 2>/dev/null || git -C "$checkout" rev-parse HEAD)}
if [ ! -x "$work/code/.venv/bin/escp" ]; then
    git clone -q "$checkout" "$work/code"
    git -C "$work/code" checkout -q "$commit"
    python3 -m venv "$work/code/.venv"
    "$work/code/.venv/bin/pip" install -q -e "$work/code"
fi
echo "$commit" > "$work/COMMIT"
[ "$(git -C "$work/code" rev-parse HEAD)" = "$commit" ] || {
    echo "$work/code is not at $commit"; exit 1; }
mkdir -p "$work/$name"
for saved in "$records"/*/; do  # the runs finished before, perhaps on another machine
    [ -d "$saved" ] && [ ! -e "$work/$name/$(basename "$saved")" ] && cp -r "$saved" "$work/$name/"
done

save() {  # copy each finished run's record into RECORDS (skipping those already there)
    for run in "$work/$name"/*/; do
        run=${run%/}
        grep -q '"finished"' "$run/status.json" 2>/dev/null || continue
        [ -f "$run/eval.json" ] || continue
        [ -f "$records/$(basename "$run")/eval.json" ] && continue
        mkdir -p "$records/$(basename "$run")"
        cp "$run"/{config.json,status.json,metrics.csv,eval.json} "$records/$(basename "$run")/"
        echo "saved $(basename "$run")"
    done
}

export TORCH_EXTENSIONS_DIR="$work/torch_extensions"
"$work/code/.venv/bin/escp" sweep "$@" --out "$work/$name" --workers "$workers" &
sweep=$!
trap 'kill -TERM $sweep 2>/dev/null; wait $sweep; save; exit 143' TERM INT
while kill -0 "$sweep" 2>/dev/null; do
    save
    sleep 60 & wait $! || true
done
wait "$sweep" || status=$?
save
exit "${status:-0}"
