#!/usr/bin/env bash
# The GPU path in one short run (at most 10 minutes): the tests marked `cuda`, then one timed training cycle of
# the FetchMovingObstacle bbox_hgg config with device=cuda (the encoder, the acting policy and the learner on the
# GPU; MuJoCo and the renderer on the CPU) through benchmarks/cycle_cost.py, printing its stage figures and its
# JSON line. On a machine without CUDA the cuda tests skip, the script says so and exits 0.
#
#   bash benchmarks/gpu_check.sh            # from the repository root
#   CYCLE_OVERRIDES="episodes=20" bash benchmarks/gpu_check.sh   # extra train.py overrides for the cycle
set -u
cd "$(dirname "$0")/.."
export PYTHONPATH="$PWD${PYTHONPATH:+:$PYTHONPATH}"
export MUJOCO_GL="${MUJOCO_GL:-egl}" LP_NUM_THREADS="${LP_NUM_THREADS:-0}"
PY="${PYTHON:-python}"
TESTS_LIMIT="${TESTS_LIMIT:-300}"     # seconds for the cuda tests
CYCLE_LIMIT="${CYCLE_LIMIT:-270}"     # seconds for the cycle benchmark (both: at most 10 minutes)

cuda=$("$PY" -c "import torch; print(int(torch.cuda.is_available()))" 2>/dev/null || echo 0)
if [ "$cuda" = "1" ]; then
    "$PY" -c "import torch; print('GPU:', torch.cuda.get_device_name(0), '| torch', torch.__version__, '| CUDA', torch.version.cuda)"
else
    echo "no CUDA device here: the tests marked cuda must skip; no cycle is timed"
fi

echo "== tests marked cuda (timeout ${TESTS_LIMIT}s)"
timeout "$TESTS_LIMIT" "$PY" -m pytest -q -p no:xdist -p no:cacheprovider -m cuda tests/train/test_gpu_path.py
rc_tests=$?
if [ "$cuda" != "1" ]; then
    # pytest exits 0 when every selected test skipped; anything else is a broken skip path
    if [ "$rc_tests" -ne 0 ]; then echo "the cuda tests did not skip cleanly (pytest exit $rc_tests)"; exit "$rc_tests"; fi
    echo "CPU-only: the cuda tests skipped cleanly"
    exit 0
fi

echo "== one timed cycle with device=cuda (after a warm-up cycle; timeout ${CYCLE_LIMIT}s)"
# shellcheck disable=SC2086
timeout "$CYCLE_LIMIT" "$PY" benchmarks/cycle_cost.py --cycles 1 -- task=FetchMovingObstacle method=bbox_hgg \
    q_min=-50 threads=1 eval_every=2 eval_async=true device=cuda ${CYCLE_OVERRIDES:-}
rc_cycle=$?
echo "== gpu_check: cuda tests exit $rc_tests, cycle benchmark exit $rc_cycle (124: ran past its timeout)"
[ "$rc_tests" -eq 0 ] && [ "$rc_cycle" -eq 0 ]
