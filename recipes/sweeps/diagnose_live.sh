#!/usr/bin/env bash
# The diagnosis of running runs as they go (issue: why a run parks or collapses): every EVERY seconds (default
# 1800), for each run folder below ROOT (default runs/ab) that is still training (no result.json), run
# recipes/diagnose.py on its latest checkpoint and the one before (the critic on crossing against parking, what HER
# and the energy sampler feed the updates, how the actor and the critic moved between the two) and keep its JSON
# line in results/<the run's path below runs>/diagnosis/cycle<NNNNNN>.json beside the archived logs.
#
#   bash recipes/sweeps/diagnose_live.sh &        # beside a sweep; it only reads the run folders
#
# Kept checkpoints rotate (a run keeps its latest two), so this is the only record of the stretches between the kept
# ones, and a checkpoint can vanish while diagnose.py reads it: each sample reads a snapshot instead, the two
# checkpoint folders hard-linked (no data copied) beside a copy of the config and the logs in runs/.diagnose/, taken
# again (up to 3 times) if the trainer rotated a folder away while it was taken. ONCE=1: one round, then exit.
set -uo pipefail
cd "$(dirname "$0")/../.."
export MUJOCO_GL=egl LP_NUM_THREADS=0 OMP_NUM_THREADS=1
export PYTHONPATH="$PWD${PYTHONPATH:+:$PYTHONPATH}"   # this checkout's bbhgg, whatever the environment has installed
ROOT=${ROOT:-runs/ab}
EVERY=${EVERY:-1800}
EPISODES=${EPISODES:-20}
SNAPS=${SNAPS:-runs/.diagnose}            # on the runs' file system: hard links do not cross file systems

snapshot() {  # snapshot <run> <dst> <checkpoint>...: the run's config, logs and these checkpoints, or fail
  local run=$1 dst=$2; shift 2
  rm -rf "$dst" && mkdir -p "$dst" && cp "$run/config.json" "$dst/" && cp -r "$run/log" "$dst/log" || return 1
  local c
  for c in "$@"; do cp -al "$run/$c" "$dst/$c" 2>/dev/null || return 1; done
}

while true; do
  for run in "$ROOT"/*/*/seed*; do
    [ -f "$run/latest" ] && [ ! -f "$run/result.json" ] || continue
    line=""
    for attempt in 1 2 3; do
      latest=$(cat "$run/latest")
      before=$(ls -d "$run"/latest-[0-9]* 2>/dev/null | sort | tail -2 | head -1 | xargs -r basename)
      out=${RESULTS:-results}/${run#runs/}/diagnosis/cycle${latest#latest-}.json
      [ -f "$out" ] && break
      snap=$SNAPS/$(echo "${run#runs/}" | tr / _)
      if [ "$before" = "$latest" ]; then tags="[$latest]"; set -- "$latest"; else tags="[$before,$latest]"; set -- "$before" "$latest"; fi
      snapshot "$run" "$snap" "$@" || { sleep 5; continue; }
      line=$(python recipes/diagnose.py run_dir="$snap" "tags=$tags" episodes=$EPISODES batches=10 2>"$snap.err" | tail -1)
      rm -rf "$snap"
      [ "${line:0:1}" = "{" ] && break
      line=""
    done
    [ -f "$out" ] && continue
    if [ -n "$line" ]; then
      mkdir -p "$(dirname "$out")"
      # the run's own path in the record, not the snapshot's
      printf '%s\n' "$line" | python -c 'import json, sys; d = json.loads(sys.stdin.read()); d["run"] = sys.argv[1]; print(json.dumps(d))' "$run" > "$out.tmp" \
        && mv "$out.tmp" "$out"
    else
      echo "$(date -u +%FT%TZ) $run: diagnose.py failed at $latest (3 snapshots); its last error lines:" >&2
      tail -n 5 "$snap.err" 2>/dev/null | sed 's/^/    /' >&2
    fi
    rm -f "$snap.err"
  done
  [ "${ONCE:-0}" = 1 ] && exit 0
  sleep "$EVERY"
done
