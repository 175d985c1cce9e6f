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


@pytest.mark.parametrize("workers,learner", [(1, "ddpg"), (2, "ddpg"), (1, "td3")])
def test_resumed_run_repeats_an_uninterrupted_one(tmp_path, workers, learner):
    """2 cycles, a stop, a resume to 4 cycles log exactly what 4 cycles in one go log, and another seed logs other
    losses (every generator is in the checkpoint; with collector_workers=2 the workers reseed from the learner's
    checkpointed batch seeds; TD3's delayed-actor step count and its smoothing noise's generator too)."""
    keys = ("loss/loss_value", "loss/loss_actor", "train/success", "train/pool", "test/final_distance")
    two = [f"collector_workers={workers}", f"learner={learner}", "cycles=2"]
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
    assert whole == split       # so two fresh runs of one seed log the same 2 first cycles too
    if (workers, learner) == (1, "ddpg"):   # ... and another seed does not
        p = subprocess.run(_cmd(tmp_path / "other", *two, "task.epochs=1", "seed=1"), capture_output=True,
                           text=True, env=ENV, timeout=600)
        assert p.returncode == 0, p.stdout[-2000:] + p.stderr[-2000:]
        other = _scalars(tmp_path / "other", "loss/loss_value")
        assert other != whole["loss/loss_value"][:2]


# --- kills at chosen points: the logs of a killed and resumed run equal an uninterrupted run's (issue 50, point 5)
KILLER = '''
import os, runpy, signal, sys
import bbhgg.train, bbhgg.train.learner, bbhgg.train.update
point, at = os.environ["BBHGG_KILL_POINT"], int(os.environ["BBHGG_KILL_AT"])
save, update, calls = bbhgg.train.save_checkpoint, bbhgg.train.update.ddpg_update, [0]
def save_checkpoint(run_dir, step, state, *args, **kwargs):
    if point == "before_checkpoint" and kwargs.get("tag", "latest") == "latest" and step == at:
        os.kill(os.getpid(), signal.SIGKILL)     # the cycle's rows are logged, its checkpoint not written
    return save(run_dir, step, state, *args, **kwargs)
def ddpg_update(*args, **kwargs):
    calls[0] += 1
    if point == "update" and calls[0] == at:
        os.kill(os.getpid(), signal.SIGKILL)     # in the middle of a cycle's updates
    return update(*args, **kwargs)
bbhgg.train.save_checkpoint, bbhgg.train.update.ddpg_update = save_checkpoint, ddpg_update
bbhgg.train.learner.ddpg_update = ddpg_update   # what DDPGLearner.update calls
sys.argv = sys.argv[1:]
runpy.run_path(sys.argv[0], run_name="__main__")
'''


def _all_scalars(run_dir) -> dict[str, list[str]]:
    root = Path(run_dir) / "log" / "scalars"
    return {p.relative_to(root).as_posix(): p.read_text().splitlines() for p in sorted(root.rglob("*.csv"))}


def _without_timings(logs: dict[str, list[str]]) -> dict[str, list[str]]:
    """The time/* files (wall-clock and CPU seconds) by their steps only; every other file row by row."""
    return {k: [r.split(",")[0] for r in rows] if k.startswith("time/") else rows for k, rows in logs.items()}


@pytest.mark.parametrize("eval_async", [False, True])
def test_killed_and_resumed_runs_log_what_an_uninterrupted_run_logs(tmp_path, eval_async):
    """Killed -9 after cycle 2's rows are logged but before its checkpoint, then (resumed) in the middle of cycle
    4's updates, then resumed to the end: every CSV file equals an uninterrupted run's, row by row (the time/*
    files' steps; their seconds differ), no step logged twice or missing, with the tests in this process or in a
    worker (eval_async, logged when they arrive at their own, earlier, step)."""
    common = ["cycles=5", f"eval_async={str(eval_async).lower()}"]
    whole = tmp_path / "whole"
    p = subprocess.run(_cmd(whole, *common), capture_output=True, text=True, env=ENV, timeout=600)
    assert p.returncode == 0, p.stdout[-2000:] + p.stderr[-2000:]
    killer = tmp_path / "killer.py"
    killer.write_text(KILLER)
    run = tmp_path / "killed"
    per_cycle = 4 * 2           # episodes x updates_per_episode; the second start does cycles 2, 3, then 4 (killed)
    for point, at in (("before_checkpoint", 2), ("update", 2 * per_cycle + per_cycle // 2)):
        env = {**ENV, "BBHGG_KILL_POINT": point, "BBHGG_KILL_AT": str(at), "PYTHONPATH": str(ROOT)}
        p = subprocess.run([sys.executable, str(killer), *_cmd(run, *common)[1:]], capture_output=True, text=True,
                           env=env, timeout=600)
        assert p.returncode == -signal.SIGKILL, p.stdout[-2000:] + p.stderr[-2000:]
        saved = int((run / "latest").read_text().strip().split("-")[-1])
        assert saved == {"before_checkpoint": 1, "update": 3}[point]
        logged = int(_all_scalars(run)["train/success.csv"][-1].split(",")[0])
        assert logged == {"before_checkpoint": 2, "update": 3}[point]    # rows past the checkpoint, or none
    p = subprocess.run(_cmd(run, *common), capture_output=True, text=True, env=ENV, timeout=600)
    assert p.returncode == 0 and "resumed from" in p.stdout, p.stdout[-2000:] + p.stderr[-2000:]
    expected, got = _without_timings(_all_scalars(whole)), _without_timings(_all_scalars(run))
    assert sorted(got) == sorted(expected)
    for name in expected:
        assert got[name] == expected[name], name
    steps = [int(r.split(",")[0]) for r in got["train/success.csv"]]
    assert steps == [1, 2, 3, 4, 5] and [int(r.split(",")[0]) for r in got["test/success.csv"]] == steps
