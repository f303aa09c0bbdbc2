# Sourced by run_tier1b.sh and run_tier1b_baselines.sh (amendment 10): run_threads ALGO SEEDS
# prints the torch thread count for those runs: THREADS, else the count the run's folder was
# started with (a resume must keep it: --resume refuses another), else 1.
run_threads() {
    local algo=$1 seed count=${THREADS:-}
    shift
    for seed in "$@"; do
        [ -n "$count" ] && break
        count=$(python3 -c 'import json, sys; print(json.load(open(sys.argv[1]))["threads"])' \
            "tier1b/halfcheetah-gravity-$algo-$seed/config.json" 2>/dev/null) || count=""
    done
    echo "${count:-1}"
}
