#!/usr/bin/env bash
# The A/B's last step (docs/learner-ab.md, "A/B: DDPG against TD3"): the config the FetchMovingObstacle A/Bs chose (the
# first A/B's arm, or the second's where the first's arm missed a target), on FetchSlideObstacle (benchmark config,
# 300 cycles), seeds 101-103; each finished run's best checkpoint evaluated on 300 held-out episodes of eval seed
# 20261223. The runs also test an average of the actor (average=five_cycles, which leaves training unchanged) and
# evaluate its best checkpoint (best_average), so that whichever actor the third A/B chooses has its figures
# (docs/learner-ab.md, "The third candidate"). It refuses to start before the A/Bs that decide the config are finished
# and evaluated.
#
#   bash recipes/sweeps/ab_FetchSlideObstacle.sh       # starts, or resumes, every run; safe to re-run
#   python recipes/benchmark.py ab results/ab/FetchSlideObstacle --chosen ddpg   # the A/Bs' arm: this step chooses nothing
#
# Runs go to runs/ab/FetchSlideObstacle/<arm>/seed<k>, two side by side (101 then 103, and 102), or with LANES=3
# all three at once (a run's results do not depend on what runs beside it: the learner changes its thread count
# only where that cannot change a result); a stopped run is resumed by the next call, never dropped. Lane output:
# runs/ab/FetchSlideObstacle-<k>.log.
set -uo pipefail
cd "$(dirname "$0")/../.."
source recipes/sweeps/_lib.sh
EVAL_SEED=20261223
EVAL_EPISODES=300

ARM=$(chosen arm) || exit 1
OVERRIDES=$(chosen overrides) || exit 1
echo "arm (the FetchMovingObstacle A/Bs' choice): $ARM ($OVERRIDES)"
mkdir -p runs/ab

run() {  # run <seed>
  local dir=runs/ab/FetchSlideObstacle/$ARM/seed$1
  archived_done "$dir" best best_average && return 0
  may_start "$dir" || return 0
  train_to_end "$dir" benchmark=FetchSlideObstacle $OVERRIDES average=five_cycles seed="$1" || return 1
  evaluate_once "$dir" best $EVAL_SEED $EVAL_EPISODES
  evaluate_once "$dir" best_average $EVAL_SEED $EVAL_EPISODES
  archive runs/ab
}

archive_every runs/ab
if [ "${LANES:-2}" -ge 3 ]; then
  run 101 >> runs/ab/FetchSlideObstacle-1.log 2>&1 &
  A=$!
  run 103 >> runs/ab/FetchSlideObstacle-3.log 2>&1 &
  C=$!
else
  ( run 101; run 103 ) >> runs/ab/FetchSlideObstacle-1.log 2>&1 &
  A=$!
  C=
fi
run 102 >> runs/ab/FetchSlideObstacle-2.log 2>&1 &
B=$!
finish_lanes runs/ab $A $B $C
