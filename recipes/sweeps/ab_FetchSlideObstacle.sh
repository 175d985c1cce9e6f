#!/usr/bin/env bash
# The A/B's second step (docs/results.md, "A/B: DDPG against TD3"): the arm the FetchMovingObstacle A/B chose, on
# FetchSlideObstacle (benchmark config, 300 cycles), seeds 101-103; each finished run's best checkpoint evaluated on
# 300 held-out episodes of eval seed 20261223. It refuses to start before all 12 FetchMovingObstacle runs are
# finished and evaluated.
#
#   bash recipes/sweeps/ab_FetchSlideObstacle.sh       # starts, or resumes, every run; safe to re-run
#   python recipes/benchmark.py ab results/ab/FetchSlideObstacle
#
# Runs go to runs/ab/FetchSlideObstacle/<arm>/seed<k>, two side by side; a stopped run is resumed by the next
# call, never dropped. Lane output: runs/ab/FetchSlideObstacle-<k>.log.
set -uo pipefail
cd "$(dirname "$0")/../.."
export MUJOCO_GL=egl LP_NUM_THREADS=0 OMP_NUM_THREADS=1
EVAL_SEED=20261223
EVAL_EPISODES=300

ab=$(python recipes/benchmark.py ab "${RESULTS:-results}/ab/FetchMovingObstacle" --complete 6 | tail -1) || exit 1
ARM=$(python -c 'import json, sys; print(next(a for a, s in json.loads(sys.argv[1]).items() if s["chosen"]))' "$ab")
echo "arm (the FetchMovingObstacle A/B's choice): $ARM"
mkdir -p runs/ab

run() {  # run <seed>
  local dir=runs/ab/FetchSlideObstacle/$ARM/seed$1
  if [ ! -f "$dir/result.json" ]; then
    for attempt in 1 2 3; do
      python recipes/train.py benchmark=FetchSlideObstacle learner=$ARM seed=$1 run_dir=$dir && break
      echo "$(date -u +%FT%TZ) seed $1: train.py exited $?, resuming (attempt $attempt)"
      sleep 30
    done
  fi
  [ -f "$dir/result.json" ] || { echo "seed $1 did not finish; the next call resumes it"; return 1; }
  [ -f "$dir/eval-best.json" ] || python recipes/evaluate.py run_dir=$dir tag=best episodes=$EVAL_EPISODES seed=$EVAL_SEED
  python recipes/archive_runs.py runs/ab --dst "${RESULTS:-results}" > /dev/null
}

( while sleep 1800; do python recipes/archive_runs.py runs/ab --dst "${RESULTS:-results}" > /dev/null; done ) &
ARCHIVER=$!
trap 'kill $ARCHIVER 2>/dev/null' EXIT
( run 101; run 103 ) >> runs/ab/FetchSlideObstacle-1.log 2>&1 &
A=$!
run 102 >> runs/ab/FetchSlideObstacle-2.log 2>&1 &
B=$!
rc=0
wait $A || rc=1
wait $B || rc=1
exit $rc
