#!/usr/bin/env bash
# The README's report example: every entry on gridworld, seeds 0-2, the paper preset (33 runs,
# 4.8 core-hours, measured), trained from a clone of this repository at one commit, each
# finished run's record kept in runs/ beside this script (docs/recorded_sweep.sh).
#
#   docs/report-example/sweep.sh WORK [COMMIT] [WORKERS]   # from the checkout's root; resumable
#   docs/report-example/report.sh   # the report, once all 33 are saved (with the paper form's rows)
#
# Its 33 runs trained at commit 7c0e007, where `osi` and `dm` were ESCP's window form; at a
# later commit the same names train the paper's form (docs/algorithms/osi.md).
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
work=${1:?usage: sweep.sh WORK [COMMIT] [WORKERS]}
exec "$here/../recorded_sweep.sh" "$work" "$here/runs" "${2:-}" "${3:-2}" grid \
    --suites gridworld \
    --algos escp escp-dyn sac oracle osi dm sac-rnn pearl promp escp-no-ce escp-curl \
    --seeds 0 1 2
