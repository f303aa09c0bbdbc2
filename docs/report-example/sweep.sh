#!/usr/bin/env bash
# The README's report example: every entry on gridworld, seeds 0-2, the paper preset (33 runs,
# 4.8 core-hours, measured), trained from a clone of this repository at one commit, in a
# folder outside git. As each run finishes, its record (config.json, status.json, metrics.csv,
# eval.json: what `escp report` reads; never the checkpoint) is copied into runs/ beside this
# script, to be committed, so a lost machine costs only the runs in progress: on a new one the
# records are copied back and the sweep skips them as finished.
#
#   docs/report-example/sweep.sh WORK [COMMIT] [WORKERS]   # from the checkout's root; resumable
#   escp report docs/report-example/runs --out docs/report-example --format png pdf  # all 33 saved
#
# WORK (e.g. /work/studies/report-example) gets code/ (the clone, with its .venv), grid/ (the
# sweep) and COMMIT; COMMIT defaults to the one WORK/COMMIT names, else this checkout's HEAD.
set -euo pipefail
work=${1:?usage: sweep.sh WORK [COMMIT] [WORKERS]}
records="$(cd "$(dirname "$0")" && pwd)/runs"
checkout="$(cd "$(dirname "$0")/../.." && pwd)"
mkdir -p "$work" "$records"
commit=${2:-$(cat "$work/COMMIT" 2>/dev/null || git -C "$checkout" rev-parse HEAD)}
workers=${3:-2}
if [ ! -x "$work/code/.venv/bin/escp" ]; then
    git clone -q "$checkout" "$work/code"
    git -C "$work/code" checkout -q "$commit"
    python3 -m venv "$work/code/.venv"
    "$work/code/.venv/bin/pip" install -q -e "$work/code"
fi
echo "$commit" > "$work/COMMIT"
[ "$(git -C "$work/code" rev-parse HEAD)" = "$commit" ] || {
    echo "$work/code is not at $commit"; exit 1; }
mkdir -p "$work/grid"
for saved in "$records"/*/; do  # the runs finished before, perhaps on another machine
    [ -d "$saved" ] && [ ! -e "$work/grid/$(basename "$saved")" ] && cp -r "$saved" "$work/grid/"
done

save() {  # copy each finished run's record into runs/ (skipping those already there)
    for run in "$work"/grid/*/; do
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
"$work/code/.venv/bin/escp" sweep --suites gridworld \
    --algos escp escp-dyn sac oracle osi dm sac-rnn pearl promp escp-no-ce escp-curl \
    --seeds 0 1 2 --out "$work/grid" --workers "$workers" &
sweep=$!
trap 'kill -TERM $sweep 2>/dev/null; wait $sweep; save; exit 143' TERM INT
while kill -0 "$sweep" 2>/dev/null; do
    save
    sleep 60 & wait $! || true
done
wait "$sweep" || status=$?
save
exit "${status:-0}"
