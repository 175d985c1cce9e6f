#!/usr/bin/env bash
# The diagnosis of running runs as they go (issue: why a run parks or collapses): every EVERY seconds (default
# 1800), for each run folder below ROOT (default runs/ab) that is still training (no result.json), run
# recipes/diagnose.py on its latest checkpoint and the one before (the critic on crossing against parking, what HER
# and the energy sampler feed the updates, how the actor and the critic moved between the two) and keep its JSON
# line in results/<the run's path below runs>/diagnosis/cycle<NNNNNN>.json beside the archived logs.
#
#   bash recipes/sweeps/diagnose_live.sh &        # beside a sweep; it only reads the run folders
#
# A checkpoint is read while its trainer goes on (checkpoints are whole folders behind an atomically replaced
# pointer); kept checkpoints rotate, so this is the only record of the stretches between the kept ones.
set -uo pipefail
cd "$(dirname "$0")/../.."
export MUJOCO_GL=egl LP_NUM_THREADS=0 OMP_NUM_THREADS=1
ROOT=${ROOT:-runs/ab}
EVERY=${EVERY:-1800}
EPISODES=${EPISODES:-20}
while true; do
  for run in "$ROOT"/*/*/seed*; do
    [ -f "$run/latest" ] && [ ! -f "$run/result.json" ] || continue
    latest=$(cat "$run/latest")
    before=$(ls -d "$run"/latest-[0-9]* 2>/dev/null | sort | tail -2 | head -1 | xargs -r basename)
    out=${RESULTS:-results}/${run#runs/}/diagnosis/cycle${latest#latest-}.json
    [ -f "$out" ] && continue
    mkdir -p "$(dirname "$out")"
    tags="[$before,$latest]"; [ "$before" = "$latest" ] && tags="[$latest]"
    if line=$(python recipes/diagnose.py run_dir="$run" "tags=$tags" episodes=$EPISODES batches=10 2>/dev/null | tail -1) \
        && [ "${line:0:1}" = "{" ]; then
      printf '%s\n' "$line" > "$out.tmp" && mv "$out.tmp" "$out"
    else
      echo "$(date -u +%FT%TZ) $run: diagnose.py failed at $latest" >&2
    fi
  done
  sleep "$EVERY"
done
