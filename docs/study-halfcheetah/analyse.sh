#!/usr/bin/env bash
# The study's results, once a tier is complete (docs/study-halfcheetah.md: no result is read
# before): the decision rules (decide.py) and the report (escp report), from the saved records.
# Refuses while a record of the tier is missing.
#   docs/study-halfcheetah/analyse.sh        # tier 1: runs/ into decisions.md and report/
#   docs/study-halfcheetah/analyse.sh 1b     # tier 1b's rows (runs-tier1b/) beside tier 1's:
#                                            # decisions-tier1b.md and report-tier1b/
# From the main checkout, with its .venv.
set -euo pipefail
here=$(cd "$(dirname "$0")" && pwd)
root=$(cd "$here/../.." && pwd)
py=${PYTHON:-$root/.venv/bin/python}
escp=${ESCP:-$root/.venv/bin/escp}
tier=${1:-1}
case $tier in
    1) records=runs algos="escp sac oracle osi dm" ;;
    1b) records=runs-tier1b algos="escp osi dm" ;;
    *) echo "usage: analyse.sh [1|1b] (the tier; 1 unless given), got $tier" >&2 && exit 2 ;;
esac
missing=()
for algo in $algos; do
    for seed in 0 1 2; do
        [ -f "$here/$records/halfcheetah-gravity-$algo-$seed/eval.json" ] || missing+=("$algo-$seed")
    done
done
if [ ${#missing[@]} -gt 0 ]; then
    echo "tier $tier is not complete: no record of ${missing[*]} in $records/; nothing is read before it is" >&2
    exit 1
fi
export OMP_NUM_THREADS=1
# the methods' full names (escp report's) and their rows' labels; the rows follow the order of
# the --label flags
budget="--total-steps 300000 --precision fp32"
escp_row=(--label "escp $budget=escp")
bounds=()
for algo in sac oracle; do  # no encoder: --precision is not theirs (their configs said fp32)
    bounds+=(--label "$algo --total-steps 300000=$algo")
done
# tier 1's osi and dm read ESCP's window (their records load as that form since the paper's
# form became the default, 2026-12-21: docs/algorithms/osi.md)
window="$budget --encoder.full-history False --sac.target-latent reused"
osi_window=(--label "osi $window --objective.osi-target context=osi (ESCP's window)")
dm_window=(--label "dm $window=dm (ESCP's window)")
if [ "$tier" = 1 ]; then
    "$py" "$here/decide.py" "$here/runs" > "$here/decisions.md"
    "$escp" report "$here/runs" --out "$here/report" --format png pdf \
        "${escp_row[@]}" "${bounds[@]}" "${osi_window[@]}" "${dm_window[@]}"
    echo "written: $here/decisions.md and $here/report/"
    exit 0
fi
# tier 1b (amendments 8-10): the authors' gravity configuration of escp, and osi and dm in the
# paper's form under their plain names, each beside its tier-1 row, the bounds last
"$py" "$here/decide.py" "$here/runs" --rows "$here/runs-tier1b" > "$here/decisions-tier1b.md"
"$escp" report "$here/runs" "$here/runs-tier1b" --out "$here/report-tier1b" --format png pdf \
    "${escp_row[@]}" \
    --label "escp $budget --objective.variant authors=escp (the authors' gravity configuration)" \
    --label "osi $budget=osi" "${osi_window[@]}" --label "dm $budget=dm" "${dm_window[@]}" \
    "${bounds[@]}"
echo "written: $here/decisions-tier1b.md and $here/report-tier1b/"
