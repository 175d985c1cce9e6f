#!/usr/bin/env bash
# The learning check of the bf16 learner (docs/learner-ab.md, "Learning check: the learner in bfloat16"): the
# FetchMovingObstacle benchmark config with learner.precision=bfloat16, seeds 141-143, 152 cycles; each finished
# run's best checkpoint evaluated on 300 held-out episodes of eval seed 20261223 (the A/Bs' set, so its figures
# compare with the A/B tables). On a CPU without native bf16 the runs are the same computation, emulated and
# slower (about 4x for the matrix products).
#
#   bash recipes/sweeps/pinned.sh <commit> recipes/sweeps/precision_check.sh     # starts, or resumes, every run
#   python recipes/benchmark.py same_learning --before results/ab/FetchMovingObstacle/ddpg \
#       --before results/ab2/FetchMovingObstacle/ddpg --before results/ab3/FetchMovingObstacle/ddpg \
#       --after results/precision/FetchMovingObstacle/ddpg_bf16
#
# Runs go to runs/precision/FetchMovingObstacle/ddpg_bf16/seed<k>, LANES (default 2) side by side; a stopped run is
# resumed by the next call, never dropped. Lane output: runs/precision/lane<k>.log.
set -uo pipefail
cd "$(dirname "$0")/../.."
source recipes/sweeps/_lib.sh
LANES=${LANES:-2}
EVAL_SEED=20261223
EVAL_EPISODES=300

python -c 'import sys; from bbhgg._precision import native_bf16; sys.exit(0 if native_bf16() else 1)' ||
  echo "this CPU has no native bf16: bf16 is emulated here, the runs go on slower"

QUEUE=()
for s in 141 142 143; do QUEUE+=("FetchMovingObstacle/ddpg_bf16/seed$s benchmark=FetchMovingObstacle learner=ddpg learner.precision=bfloat16 seed=$s"); done

job() {
  local dir=$1; shift
  archived_done "$dir" best && return 0
  may_start "$dir" || return 3
  train_to_end "$dir" "$@" || return 1
  evaluate_once "$dir" best $EVAL_SEED $EVAL_EPISODES
  archive runs/precision
}

run_queue runs/precision "$LANES" job
