#!/usr/bin/env bash
# Tier 1b's next run, started in one command at a session's start (amendment 10: one GRU run at a
# time, alone on the 2 cores). Takes the first run of the order whose record is not yet saved in
# runs-tier1b/ beside this script; builds its clone at the amendment's commit (with its .venv)
# if this machine lacks it, copies the run scripts into the study folder, and starts the run
# with THREADS=2 and its watcher (finish_one.sh, which evaluates, exports and saves the record).
# A run folder already there (the same machine back) is resumed from its checkpoint, at the
# thread count it was started with (--resume refuses another). Refuses while a study process
# or another training runs. The run log entry is still written by hand.
#   docs/study-halfcheetah/next_run.sh [STUDY_FOLDER]   # /work/studies/halfcheetah by default
#   DRY=1 docs/study-halfcheetah/next_run.sh            # DRY set to anything: say what it
#                                                       # would start, start nothing
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
checkout="$(cd "$here/../.." && pwd)"
study=${1:-/work/studies/halfcheetah}
order="escp-2 osi-0 dm-0 osi-1 dm-1 osi-2 dm-2"  # amendment 10 (escp-0 and escp-1 are saved)
next=""
for run in $order; do
    [ -f "$here/runs-tier1b/halfcheetah-gravity-$run/eval.json" ] || { next=$run; break; }
done
[ -n "$next" ] || { echo "every run of tier 1b's order is saved"; exit 0; }
algo=${next%-*} seed=${next#*-}
if [ "$algo" = escp ]; then  # amendment 8's commit; amendment 9's for the paper-form baselines
    code=code-tier1b commit=e98f60b292828265caf61d002944e74a97900af6 script=run_tier1b.sh
    args=("$seed" 1)
else
    code=code-tier1b-baselines commit=ff1a20a2a73410b0f3e162a6c88fc5bcd5b7d734
    script=run_tier1b_baselines.sh args=("$algo" "$seed" 1)
fi
name=halfcheetah-gravity-$next
threads=2 state="from step 0"
if [ -f "$study/tier1b/$name/checkpoint.pt" ]; then
    threads="" state="resumed from its checkpoint, at its own thread count"
    grep -q '"finished"' "$study/tier1b/$name/status.json" 2>/dev/null &&
        state="trained; its watcher evaluates and saves it"
fi
echo "next: $name ($state), from $code/ at ${commit:0:7}: THREADS=$threads ./$script ${args[*]}"
[ -n "${DRY:-}" ] && exit 0
busy="escp (sweep|train|eval|export)|finish_one\.sh|evaluate_tier1\.sh|chain[0-9]*\.sh|"
busy+="recorded_sweep\.sh|run_tier1b"
if pgrep -f "$busy" > /dev/null; then
    echo "a study process or another training is running already:" >&2
    pgrep -af "$busy" >&2 || true
    exit 1
fi
mkdir -p "$study"
cd "$study"
if [ ! -x "$code/.venv/bin/escp" ]; then
    [ -d "$code" ] || git clone -q "$checkout" "$code"
    git -C "$code" checkout -q "$commit"
    python3 -m venv "$code/.venv"
    "$code/.venv/bin/pip" install -q -e "$code"
fi
[ "$(git -C "$code" rev-parse HEAD)" = "$commit" ] || { echo "$code is not at $commit" >&2; exit 1; }
echo "$commit" > "COMMIT-${code#code-}"
cp "$here"/{run_tier1b.sh,run_tier1b_baselines.sh,threads.sh,finish_one.sh,pause.sh,save_records.sh} .
THREADS=$threads setsid nohup "./$script" "${args[@]}" >> "tier1b-$next.log" 2>&1 < /dev/null &
TIER=tier1b CODE=$code setsid nohup ./finish_one.sh "$name" >> "finish-tier1b-$next.log" 2>&1 \
    < /dev/null &
echo "started $(date -u +%H:%M) UTC; logs: $study/tier1b-$next.log, finish-tier1b-$next.log"
