"""A local hydra multirun (joblib launcher) of 2 seeds x 2 methods on a tiny budget, then the plot recipe draws it."""
from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

pytestmark = pytest.mark.slow   # recipes in subprocesses: not in the fast lane (pytest -m "not slow")

ROOT = Path(__file__).resolve().parents[2]
TINY = ["experiment=small", "task=FetchPush", "cycles=2", "episodes=4", "updates_per_episode=2", "warmup_steps=100",
        "eval_episodes=4", "batch_size=32", "buffer_episodes=20", "hidden=32", "threads=1"]


def test_local_multirun_then_plot(tmp_path):
    pytest.importorskip("hydra_plugins.hydra_joblib_launcher")
    env = {**os.environ, "MUJOCO_GL": "egl", "PYTHONUNBUFFERED": "1"}
    sweep = tmp_path / "sweep"
    cmd = [sys.executable, str(ROOT / "recipes" / "train.py"), "--multirun", "hydra/launcher=joblib",
           "hydra.launcher.n_jobs=2", f"hydra.sweep.dir={tmp_path / 'hydra'}", *TINY, "seed=0,1", "method=her,hgg",
           f"run_dir={sweep}/" + "${task.name}/${method.name}/seed${seed}"]
    p = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=600, cwd=tmp_path)
    assert p.returncode == 0, p.stdout[-3000:] + p.stderr[-3000:]
    runs = sorted(r.parent.relative_to(sweep).as_posix() for r in sweep.rglob("result.json"))
    assert runs == ["FetchPush/her/seed0", "FetchPush/her/seed1", "FetchPush/hgg/seed0", "FetchPush/hgg/seed1"]
    out = tmp_path / "fig"
    p = subprocess.run([sys.executable, str(ROOT / "recipes" / "plot.py"), f"runs=[{sweep}]", f"out={out}"],
                       capture_output=True, text=True, env=env, timeout=300, cwd=tmp_path)
    assert p.returncode == 0, p.stdout[-3000:] + p.stderr[-3000:]
    assert (out / "curves-FetchPush.png").stat().st_size > 0
    summary = json.loads((out / "summary.json").read_text())
    assert set(summary["FetchPush"]) == {"her", "hgg"}
    assert all(v["seeds"] == 2 for v in summary["FetchPush"].values())
