#!/usr/bin/env bash
# Copy each finished, evaluated (evaluate_tier1.sh) and exported run of a study folder into runs/ beside this script
# (what the report reads and what survives a lost machine): config, status, metrics, the final
# evaluation and the policy; never the checkpoint (its replay is 100+ MB). Copying runs/NAME back
# into the study's tier1/ makes the sweep skip it as finished.
#   docs/study-halfcheetah/save_records.sh /work/studies/halfcheetah/tier1
#   docs/study-halfcheetah/save_records.sh /work/studies/halfcheetah/tier1b runs-tier1b
set -euo pipefail
study=${1:?usage: save_records.sh STUDY_TIER_FOLDER [RECORDS_FOLDER beside this script]}
into="$(dirname "$0")/${2:-runs}"
for run in "$study"/*/; do
    run=${run%/}
    name=$(basename "$run")
    grep -q '"finished"' "$run/status.json" 2>/dev/null || continue
    grep -q '"ood_paper_changing"' "$run/eval.json" 2>/dev/null || continue
    [ -f "$run/policy.pt" ] && grep -q "\"task_rewards\"" "$run/eval.json" || continue
    mkdir -p "$into/$name"
    cp "$run"/{config.json,status.json,metrics.csv,eval.json,policy.pt} "$into/$name/"
    echo "saved $name"
done
