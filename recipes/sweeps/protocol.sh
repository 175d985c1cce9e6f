#!/usr/bin/env bash
# The runs of the protocol declared in docs/results.md ("Protocol"): the four tasks' benchmark configs with
# bbox_hgg, the baselines hgg, ghgg and her at the same budgets, and FetchDoubleObstacle's two ablations, on the
# protocol's fresh seeds; every finished run's best and final checkpoints evaluated on 300 held-out episodes of
# eval seed 20261224.
#
#   bash recipes/sweeps/protocol.sh            # starts, or resumes, every run; safe to re-run
#   python recipes/benchmark.py summary        # the tables, from results/benchmark/
#
# The learner (and the replay, and the actor tested and shipped) are the ones the learner A/Bs chose (docs/learner-ab.md,
# "A/B"): `recipes/benchmark.py choice results/ab/FetchMovingObstacle results/ab2/FetchMovingObstacle
# results/ab3/FetchMovingObstacle`; the sweep refuses to start before the A/Bs that decide it are finished and
# evaluated. If the third A/B chose the average of the actor, the runs keep it (average=five_cycles) and the best and
# final checkpoints evaluated are the average's: best_average, and latest with actor=average. It also waits for the
# bf16 learning check (precision_check.sh), and adds learner.precision=auto if that passed.
# LANES runs go side by side (default 2); each lane takes the next run of the queue that no lane holds. A run
# that stops is resumed from its latest checkpoint by the next call (resume=true), never dropped; a finished run
# and an existing evaluation are skipped. Every 30 minutes, and after each run, the logs and evaluations are
# copied to results/benchmark/ (recipes/archive_runs.py). Lane output: runs/benchmark/lane<k>.log.
set -uo pipefail
cd "$(dirname "$0")/../.."
source recipes/sweeps/_lib.sh
LANES=${LANES:-2}
EVAL_SEED=20261224
EVAL_EPISODES=300

OVERRIDES=$(chosen final) || exit 1
TESTED=$(chosen tested) || exit 1
PRECISION=$(precision_overrides) || exit 1
echo "config (the learner A/Bs' choice): $OVERRIDES; the $TESTED actor tested and shipped; precision: ${PRECISION:-float32}"
OVERRIDES="$OVERRIDES $PRECISION"
if [ "$TESTED" = average ]; then BEST=best_average FINAL_ACTOR=average DONE="best_average latest-average"
else BEST=best FINAL_ACTOR=tested DONE="best latest"; fi

# the queue: <run folder below runs/benchmark> <overrides...>; the headline first, then baselines and ablations
QUEUE=()
add() { QUEUE+=("$*"); }
for s in 201 202 203 204 205; do add FetchMovingObstacle/bbox_hgg/seed$s benchmark=FetchMovingObstacle seed=$s; done
for t in FetchMovingCom FetchDoubleObstacle FetchSlideObstacle; do
  for s in 201 202 203; do add $t/bbox_hgg/seed$s benchmark=$t seed=$s; done
done
for t in FetchMovingObstacle FetchMovingCom FetchDoubleObstacle FetchSlideObstacle; do
  for m in hgg ghgg; do for s in 201 202 203; do add $t/$m/seed$s benchmark=$t method=$m seed=$s; done; done
  for s in 201 202; do add $t/her/seed$s benchmark=$t method=her seed=$s; done
done
for s in 201 202; do
  add FetchDoubleObstacle/bbox_hgg_no_state/seed$s benchmark=FetchDoubleObstacle method.state_extension=false method.max_obstacle_distance=null seed=$s
  add FetchDoubleObstacle/bbox_hgg_eta-1/seed$s benchmark=FetchDoubleObstacle method.eta=-1 method.eta_final=null seed=$s
done

# one run of the queue: skipped if its archive is evaluated, not started beyond NEW_RUNS (exit 3: left for another
# lane or call), else trained to its end, evaluated and archived
job() {
  local dir=$1; shift
  archived_done "$dir" $DONE && return 0
  may_start "$dir" || return 3
  train_to_end "$dir" "$@" $OVERRIDES || return 1
  evaluate_once "$dir" $BEST $EVAL_SEED $EVAL_EPISODES
  evaluate_once "$dir" latest $EVAL_SEED $EVAL_EPISODES $FINAL_ACTOR
  archive runs/benchmark
}

run_queue runs/benchmark "$LANES" job
