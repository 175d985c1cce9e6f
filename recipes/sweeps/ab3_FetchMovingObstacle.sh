#!/usr/bin/env bash
# The third A/B declared in docs/learner-ab.md ("The third candidate"): if the config the first two A/Bs chose missed a
# target (at least 5 of 6 seeds at the line, a mean best - final gap at N = 0 of at most 0.05), that config with an
# average of the actor tested beside it (average=five_cycles; training unchanged), on seeds 121-126, 152 cycles.
# Paired: each run gives both arms, <arm> (the live actor: test/, best) and <arm>_average (the average: test_average/,
# best_average); both best checkpoints are evaluated on 300 held-out episodes of eval seed 20261223. It refuses to
# start before the first two A/Bs are complete, and when their chosen arm met both targets.
#
#   bash recipes/sweeps/ab3_FetchMovingObstacle.sh     # starts, or resumes, every run; safe to re-run
#   python recipes/benchmark.py ab results/ab3/FetchMovingObstacle
#
# Runs go to runs/ab3/FetchMovingObstacle/<arm>/seed<k>, two lanes side by side (odd and even seeds); a stopped run
# is resumed by the next call, never dropped. Lane output: runs/ab3/lane<k>.log.
set -uo pipefail
cd "$(dirname "$0")/../.."
source recipes/sweeps/_lib.sh
EVAL_SEED=20261223
EVAL_EPISODES=300

ARM=$(chosen arm) || exit 1
OVERRIDES=$(chosen overrides) || exit 1
TARGETS=$(chosen targets) || exit 1
[ "$TARGETS" = missed ] || { echo "the A/Bs' arm $ARM met both targets: no third A/B"; exit 1; }
echo "the A/Bs chose $ARM ($OVERRIDES) and it missed a target: its live actor against its average (average=five_cycles)"
mkdir -p runs/ab3

lane() {  # lane <seed>...
  local seed dir
  for seed in "$@"; do
    dir=runs/ab3/FetchMovingObstacle/$ARM/seed$seed
    archived_done "$dir" best best_average && continue
    may_start "$dir" || break
    train_to_end "$dir" benchmark=FetchMovingObstacle $OVERRIDES average=five_cycles seed=$seed || return 1
    evaluate_once "$dir" best $EVAL_SEED $EVAL_EPISODES
    evaluate_once "$dir" best_average $EVAL_SEED $EVAL_EPISODES
    archive runs/ab3
  done
}

archive_every runs/ab3
lane 121 123 125 >> runs/ab3/lane1.log 2>&1 &
A=$!
lane 122 124 126 >> runs/ab3/lane2.log 2>&1 &
B=$!
finish_lanes runs/ab3 $A $B
