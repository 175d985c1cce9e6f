"""Benchmarks that must run on a fresh clone (their figures are docs/benchmarks.md's; only that they run is tested)."""
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent


@pytest.mark.slow
def test_perception_quality_runs_with_the_shipped_encoder_alone(tmp_path):
    """No MONet checkpoint, no dataset (a fresh clone): the shipped encoder is scored, their figures are null."""
    env = {**os.environ, "MUJOCO_GL": "egl", "LP_NUM_THREADS": "0"}
    proc = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "perception_quality.py"), "--quick",
                           "--cache", str(tmp_path / "cache"), "--dataset", str(tmp_path / "no_dataset")],
                          cwd=tmp_path, env=env, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    figures = json.loads(proc.stdout.strip().splitlines()[-1],       # strict JSON: no NaN or Infinity
                         parse_constant=lambda c: pytest.fail(f"{c} in the JSON line"))
    assert figures["encoder"] == "shipped" and figures["ari"] is None and figures["dataset_iou"] is None
    assert 0.5 < figures["iou"] <= 1.0 and figures["encoder_ms_per_frame"] > 0
    assert figures["index_inference_runs"].endswith("/4")
