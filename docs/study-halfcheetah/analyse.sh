#!/usr/bin/env bash
# The study's results, once tier 1 is complete (docs/study-halfcheetah.md: no result is read
# before): the decision rules (decide.py, into decisions.md) and the report (escp report, into
# report/), both from the saved records in runs/. Refuses while a tier-1 record is missing.
#   docs/study-halfcheetah/analyse.sh            # from the main checkout, with its .venv
set -euo pipefail
here=$(cd "$(dirname "$0")" && pwd)
root=$(cd "$here/../.." && pwd)
py=${PYTHON:-$root/.venv/bin/python}
escp=${ESCP:-$root/.venv/bin/escp}
missing=()
for algo in escp sac oracle osi dm; do
    for seed in 0 1 2; do
        [ -f "$here/runs/halfcheetah-gravity-$algo-$seed/eval.json" ] || missing+=("$algo-$seed")
    done
done
if [ ${#missing[@]} -gt 0 ]; then
    echo "tier 1 is not complete: no record of ${missing[*]}; nothing is read before it is" >&2
    exit 1
fi
export OMP_NUM_THREADS=1
"$py" "$here/decide.py" "$here/runs" > "$here/decisions.md"
labels=(--label "escp --total-steps 300000 --precision fp32=escp")
for algo in sac oracle; do  # no encoder: --precision is not theirs (their configs said fp32)
    labels+=(--label "$algo --total-steps 300000=$algo")
done
# tier 1's osi and dm read ESCP's window (their records load as that form since the paper's
# form became the default, 2026-12-21: docs/algorithms/osi.md)
window="--total-steps 300000 --precision fp32 --encoder.full-history False --sac.target-latent reused"
labels+=(--label "osi $window --objective.osi-target context=osi (ESCP's window)")
labels+=(--label "dm $window=dm (ESCP's window)")
"$escp" report "$here/runs" --out "$here/report" --format png pdf "${labels[@]}"
echo "written: $here/decisions.md and $here/report/"
