#!/usr/bin/env bash
# The README's report example from the saved records alone: the 33 runs of sweep.sh beside
# this script (trained at 7c0e007, where `osi` and `dm` were ESCP's window form) and the paper
# form's `osi` and `dm` on gridworld from issue 35's sweep (docs/paper-baselines/sweep.sh, at
# 6ac3462). The window forms are labelled so; the plain names are the paper's form.
#
#   docs/report-example/report.sh [OUT]   # from the checkout's root; OUT: docs/report-example
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
out=${1:-$here}
paper="$here/../paper-baselines/runs/baselines"
window="--encoder.full-history False --sac.target-latent reused"
# the rows in the README's order: a label that keeps a method's name only orders it
labels=()
for name in escp escp-dyn oracle sac osi \
    "osi $window --objective.osi-target context=osi (ESCP's window)" dm \
    "dm $window=dm (ESCP's window)" sac-rnn pearl promp escp-no-ce escp-curl; do
    case $name in *=*) labels+=(--label "$name") ;; *) labels+=(--label "$name=$name") ;; esac
done
escp report "$here/runs" "$paper"/gridworld-osi-{0,1,2} "$paper"/gridworld-dm-{0,1,2} \
    --out "$out" --format png pdf "${labels[@]}"
