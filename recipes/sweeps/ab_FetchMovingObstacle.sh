#!/usr/bin/env bash
# The learner A/B declared in docs/results.md ("A/B: DDPG against TD3"): the FetchMovingObstacle benchmark config
# with the paper's DDPG (arm ddpg) against the same config with TD3 (arm td3, learner=td3), on the same six fresh
# seeds, 152 cycles each; every run's best checkpoint then evaluated on 300 held-out episodes (eval seed 20261223).
#
#   bash recipes/sweeps/ab_FetchMovingObstacle.sh          # starts, or resumes, every run; safe to re-run
#   python recipes/benchmark.py ab results/ab/FetchMovingObstacle
#
# Two lanes run side by side (one per arm, seed after seed), so the arms stay at equal seed counts when the
# machine is cut off. A run that stops is resumed from its latest checkpoint by the next call (resume=true); a
# finished run and an existing evaluation are skipped. Every 30 minutes, and after each run, the logs and
# evaluations are copied to results/ab/ (recipes/archive_runs.py). Lane output: runs/ab/<arm>.log.
set -uo pipefail
cd "$(dirname "$0")/../.."
export MUJOCO_GL=egl LP_NUM_THREADS=0 OMP_NUM_THREADS=1   # two runs share the cores: one learner thread each
TASK=FetchMovingObstacle
SEEDS=(101 102 103 104 105 106)
EVAL_SEED=20261223
EVAL_EPISODES=300
mkdir -p runs/ab

archive() { python recipes/archive_runs.py runs/ab --dst results > /dev/null; }

lane() {  # lane <arm> [overrides...]
  local arm=$1; shift
  for seed in "${SEEDS[@]}"; do
    local dir=runs/ab/$TASK/$arm/seed$seed
    for attempt in 1 2 3; do    # a run that dies is resumed, never dropped
      python recipes/train.py benchmark=$TASK "$@" seed=$seed run_dir=$dir && break
      echo "$(date -u +%FT%TZ) $arm seed $seed: train.py exited $?, resuming (attempt $attempt)"
      sleep 30
    done
    if [ ! -f "$dir/eval-best.json" ]; then
      python recipes/evaluate.py run_dir=$dir tag=best episodes=$EVAL_EPISODES seed=$EVAL_SEED || return 1
    fi
    archive
  done
}

( while sleep 1800; do archive; done ) &
ARCHIVER=$!
trap 'kill $ARCHIVER 2>/dev/null' EXIT
lane ddpg >> runs/ab/ddpg.log 2>&1 &
A=$!
lane td3 learner=td3 >> runs/ab/td3.log 2>&1 &
B=$!
wait $A; ra=$?
wait $B; rb=$?
archive
exit $(( ra || rb ))
