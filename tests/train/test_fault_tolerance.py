"""Runs survive faults and repeat themselves: SIGKILL mid-cycle then resume, and same seed -> same metrics (issue 7)."""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

pytestmark = pytest.mark.slow   # recipes in subprocesses: not in the fast lane (pytest -m "not slow")

ROOT = Path(__file__).resolve().parents[2]
TINY = ["experiment=small", "task=FetchPush", "episodes=4", "updates_per_episode=2", "warmup_steps=100",
        "eval_episodes=4", "batch_size=32", "buffer_episodes=40", "hidden=32", "threads=1", "method=hgg"]
ENV = {**os.environ, "MUJOCO_GL": "egl", "PYTHONUNBUFFERED": "1"}


def _cmd(run_dir, *overrides):
    return [sys.executable, str(ROOT / "recipes" / "train.py"), *TINY, f"run_dir={run_dir}", *overrides]


def _scalars(run_dir, name):
    path = Path(run_dir) / "log" / "scalars" / f"{name}.csv"
    return [tuple(float(x) for x in line.split(",")) for line in path.read_text().splitlines()]


def test_sigkill_mid_cycle_then_resume(tmp_path):
    """Kill -9 while a cycle runs; the resumed run continues from the last checkpoint, losing at most that cycle."""
    run = tmp_path / "run"
    proc = subprocess.Popen(_cmd(run, "cycles=8"), stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            env=ENV)
    pointer = run / "latest"
    deadline = time.time() + 240
    while time.time() < deadline and proc.poll() is None:
        if pointer.exists() and int(pointer.read_text().strip().split("-")[-1]) >= 2:
            break
        time.sleep(0.05)
    assert proc.poll() is None, "the run ended before it could be killed:\n" + proc.stdout.read()[-2000:]
    time.sleep(0.3)                                    # into the next cycle's work
    proc.send_signal(signal.SIGKILL)
    out = proc.communicate(timeout=60)[0]
    done_cycles = out.count("] epoch ")                # progress lines printed = cycles finished before the kill
    saved = int(pointer.read_text().strip().split("-")[-1])
    assert saved >= 2 and done_cycles - saved <= 1, (saved, done_cycles)
    # resume with the same command: counters continue from the checkpoint and the run completes
    p = subprocess.run(_cmd(run, "cycles=8"), capture_output=True, text=True, env=ENV, timeout=300)
    assert p.returncode == 0, p.stdout[-2000:] + p.stderr[-2000:]
    assert "resumed from" in p.stdout and f"at cycle {saved} " in p.stdout
    result = json.loads((run / "result.json").read_text())
    assert result["cycle"] == 8 and result["env_steps"] == 8 * 4 * 50 and result["episodes"] == 8 * 4
    cycles = [int(c) for c, _ in _scalars(run, "counters/env_steps")]
    steps = [int(v) for _, v in _scalars(run, "counters/env_steps")]
    # the curve continues: every cycle 1..8 logged, the redone cycle (if any) with the same counters
    assert sorted(set(cycles)) == list(range(1, 9)) and len(cycles) - 8 <= 1
    assert dict(zip(cycles, steps)) == {k: 200 * k for k in range(1, 9)}


def test_same_seed_same_first_epoch_metrics(tmp_path):
    """Two runs of one seed and config log identical metrics; another seed does not."""
    runs = {}
    for name, seed in (("a", 0), ("b", 0), ("c", 1)):
        p = subprocess.run(_cmd(tmp_path / name, "cycles=3", f"seed={seed}"), capture_output=True, text=True,
                           env=ENV, timeout=300)
        assert p.returncode == 0, p.stdout[-2000:] + p.stderr[-2000:]
        runs[name] = {k: _scalars(tmp_path / name, k) for k in
                      ("loss/loss_value", "loss/q_pi", "test/final_distance", "train/success", "train/pool")}
    assert runs["a"] == runs["b"]
    assert runs["a"]["loss/loss_value"] != runs["c"]["loss/loss_value"]


@pytest.mark.parametrize("workers", [1, 2])
def test_resumed_run_repeats_an_uninterrupted_one(tmp_path, workers):
    """2 cycles, a stop, a resume to 4 cycles log exactly what 4 cycles in one go log (every generator is in the
    checkpoint; with collector_workers=2 the workers reseed from the learner's checkpointed batch seeds)."""
    keys = ("loss/loss_value", "train/success", "train/pool", "test/final_distance")
    two = [f"collector_workers={workers}", "cycles=2"]
    p = subprocess.run(_cmd(tmp_path / "whole", *two, "task.epochs=2"), capture_output=True, text=True, env=ENV,
                       timeout=600)
    assert p.returncode == 0, p.stdout[-2000:] + p.stderr[-2000:]
    for epochs in (1, 2):
        p = subprocess.run(_cmd(tmp_path / "split", *two, f"task.epochs={epochs}"), capture_output=True, text=True,
                           env=ENV, timeout=600)
        assert p.returncode == 0, p.stdout[-2000:] + p.stderr[-2000:]
    assert "resumed from" in p.stdout
    whole = {k: _scalars(tmp_path / "whole", k) for k in keys}
    split = {k: _scalars(tmp_path / "split", k) for k in keys}
    assert [row[0] for row in whole["train/pool"]] == [1, 2, 3, 4]
    assert whole == split
