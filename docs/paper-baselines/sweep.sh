#!/usr/bin/env bash
# Issue 35's grid-world measurements: the paper's form of `osi` and `dm` (a GRU over the whole
# episode; osi's target the authors'), beside `sac-rnn` (whose memory is the whole episode
# already), on both grid worlds; and on the authors' `gridworld-diagonal`, `escp` with the
# authors' 12 training tasks and with the authors' encoder step input. Seeds 0-2, the paper
# preset; each finished run's record kept in runs/SWEEP/ beside this script
# (docs/recorded_sweep.sh).
# About 4 core-hours on these 2-core machines (sac-rnn 17-19 min a run, the GRU entries 6-11).
#
#   docs/paper-baselines/sweep.sh WORK [COMMIT] [WORKERS]   # from the checkout's root; resumable
#   escp report docs/paper-baselines/runs/* --out reports/paper-baselines   # a report of them
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
work=${1:?usage: sweep.sh WORK [COMMIT] [WORKERS]}
run() {  # one sweep, its records in runs/NAME (two of them train gridworld-diagonal-escp-S)
    local name=$1
    shift
    "$here/../recorded_sweep.sh" "$work" "$here/runs/$name" "$commit" "$workers" "$name" "$@"
}
commit=${2:-} workers=${3:-2}
run baselines --suites gridworld gridworld-diagonal --algos osi dm sac-rnn --seeds 0 1 2
run diagonal-12-tasks --suites gridworld-diagonal --algos escp --seeds 0 1 2 --train-tasks 12
run diagonal-authors-input --suites gridworld-diagonal --algos escp --seeds 0 1 2 \
    --encoder.step-input authors
