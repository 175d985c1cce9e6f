#!/usr/bin/env bash
# The learner A/B declared in docs/learner-ab.md ("A/B: DDPG against TD3"): the FetchMovingObstacle benchmark config
# with the paper's DDPG (arm ddpg) against the same config with TD3 (arm td3, learner=td3), on the same six fresh
# seeds, 152 cycles each; every run's best checkpoint then evaluated on 300 held-out episodes (eval seed 20261223).
#
#   bash recipes/sweeps/ab_FetchMovingObstacle.sh          # starts, or resumes, every run; safe to re-run
#   python recipes/benchmark.py ab results/ab/FetchMovingObstacle
#
# Two lanes run side by side (one per arm, seed after seed), so the arms stay at equal seed counts when the
# machine is cut off. A run that stops is resumed from its latest checkpoint by the next call (resume=true); a
# finished run and an existing evaluation are skipped, and so is a run whose folder is gone but whose archive holds
# its evaluation; a run whose folder was lost unfinished starts again (its archived attempt kept in
# results/ab/<Task>/<arm>/lost/). Every 30 minutes, and after each run, the logs and evaluations are copied to
# results/ab/ (recipes/archive_runs.py). Lane output: runs/ab/<arm>.log. NEW_RUNS=<n> (see _lib.sh): each lane starts at
# most n runs from cycle 0, then stops (a pair of runs took 80 minutes on an idle 2-core host, 2-4 hours beside other
# work: start a pair only when the machine will outlive it).
set -uo pipefail
cd "$(dirname "$0")/../.."
source recipes/sweeps/_lib.sh
TASK=FetchMovingObstacle
SEEDS=(101 102 103 104 105 106)
EVAL_SEED=20261223
EVAL_EPISODES=300
mkdir -p runs/ab

lane() {  # lane <arm> [overrides...]
  local arm=$1 seed dir; shift
  for seed in "${SEEDS[@]}"; do
    dir=runs/ab/$TASK/$arm/seed$seed
    archived_done "$dir" best && continue
    may_start "$dir" || break
    train_to_end "$dir" benchmark=$TASK "$@" seed=$seed || return 1
    evaluate_once "$dir" best $EVAL_SEED $EVAL_EPISODES || return 1
    archive runs/ab
  done
}

archive_every runs/ab
lane ddpg >> runs/ab/ddpg.log 2>&1 &
A=$!
lane td3 learner=td3 >> runs/ab/td3.log 2>&1 &
B=$!
finish_lanes runs/ab $A $B
