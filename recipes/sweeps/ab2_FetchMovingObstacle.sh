#!/usr/bin/env bash
# The second A/B declared in docs/learner-ab.md ("The next candidate"): if the first A/B's chosen arm misses a target
# (at least 5 of 6 seeds at the line, a mean best - final gap at N = 0 of at most 0.05), that arm against the same
# arm with replay=starved_uniform, on seeds 111-116, 152 cycles, the same held-out evaluation (300 episodes of eval
# seed 20261223). It refuses to start before the first A/B is complete, and when its chosen arm met both targets.
#
#   bash recipes/sweeps/ab2_FetchMovingObstacle.sh     # starts, or resumes, every run; safe to re-run
#   python recipes/benchmark.py ab results/ab2/FetchMovingObstacle
#
# Runs go to runs/ab2/FetchMovingObstacle/<arm>/seed<k> (arms: <learner> and <learner>_starved_uniform), two lanes
# side by side, one per arm; a stopped run is resumed by the next call, never dropped. Lane output: runs/ab2/<arm>.log.
set -uo pipefail
cd "$(dirname "$0")/../.."
source recipes/sweeps/_lib.sh
SEEDS=(111 112 113 114 115 116)
EVAL_SEED=20261223
EVAL_EPISODES=300

first=$(chosen first) || exit 1                        # "<arm> met" or "<arm> missed"
read -r LEARNER TARGETS <<< "$first"
[ "$TARGETS" = missed ] || { echo "the first A/B's arm $LEARNER met both targets: no second A/B"; exit 1; }
echo "the first A/B chose $LEARNER and missed a target: $LEARNER against $LEARNER with replay=starved_uniform"
mkdir -p runs/ab2

lane() {  # lane <arm> [overrides...]
  local arm=$1 seed dir; shift
  for seed in "${SEEDS[@]}"; do
    dir=runs/ab2/FetchMovingObstacle/$arm/seed$seed
    archived_done "$dir" best && continue
    may_start "$dir" || break
    train_to_end "$dir" benchmark=FetchMovingObstacle learner="$LEARNER" "$@" seed=$seed || return 1
    evaluate_once "$dir" best $EVAL_SEED $EVAL_EPISODES
    archive runs/ab2
  done
}

archive_every runs/ab2
lane "$LEARNER" >> "runs/ab2/$LEARNER.log" 2>&1 &
A=$!
lane "${LEARNER}_starved_uniform" replay=starved_uniform >> "runs/ab2/${LEARNER}_starved_uniform.log" 2>&1 &
B=$!
finish_lanes runs/ab2 $A $B
