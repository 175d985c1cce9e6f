"""AsyncTester: tests in a worker process give what the same test here gives, in order, and survive a resume;
``eval_async=true`` trains exactly as the synchronous recipe and logs a test for the same cycles."""
from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch

from bbhgg.train import AsyncTester, evaluate, parse_config
from bbhgg.train.async_eval import eval_seed
from bbhgg.train.builder import make_agent, make_task_env
from bbhgg.train.evaluate import OUTCOMES

ROOT = Path(__file__).resolve().parents[2]
TINY = ["experiment=small", "task=FetchPush", "episodes=4", "updates_per_episode=2", "warmup_steps=100",
        "eval_episodes=4", "batch_size=32", "buffer_episodes=40", "hidden=32", "threads=1", "method=hgg"]
ENV = {**os.environ, "MUJOCO_GL": "egl", "PYTHONUNBUFFERED": "1"}


@pytest.fixture(scope="module")
def setup():
    cfg = parse_config({"task": {"name": "FetchMovingObstacle"}, "method": {"name": "real"}, "hidden": 16})
    env = make_task_env(cfg, 3, 0)
    policies = []
    for seed in (0, 1):                     # two different (untrained) policies
        torch.manual_seed(seed)
        agent = make_agent(cfg, env)
        agent.normalizer.update(env.rollout(5))
        policies.append(agent.policy)
    return cfg, env, policies


@pytest.mark.slow
def test_worker_repeats_the_test_here_in_order(setup):
    cfg, env, (p0, p1) = setup
    tester = AsyncTester(cfg, n_envs=3, seed=123)
    try:
        tester.submit(2, p0, payload="a")
        tester.submit(4, p1, payload="b")
        tester.submit(2, p0, payload="c")
        out = tester.wait_all()
        assert len(tester) == 0 and tester.ready() == []
    finally:
        tester.close()
    assert [(s, p) for s, _, p in out] == [(2, "a"), (4, "b"), (2, "c")]
    expected = {}
    for step, policy in ((2, p0), (4, p1)):
        env.set_seed(eval_seed(123, step), static_seed=True)
        expected[step] = evaluate(env, policy, goal_centres=env.base_env.task.goal_centres)   # outcomes too
    for step, result, _ in out:
        assert result["seconds"] > 0 and result["cpu_seconds"] > 0
        assert {k: result[k] for k in expected[step]} == expected[step]
    # the same weights at another step run other episodes
    assert out[0][1]["final_distance"] != out[1][1]["final_distance"]


@pytest.mark.slow
def test_state_dict_requeues_pending_tests(setup):
    cfg, _, (p0, p1) = setup
    first = AsyncTester(cfg, n_envs=3, seed=5)
    try:
        first.submit(1, p0, payload={"x": 1})
        first.submit(3, p1)
        state = first.state_dict()          # taken while the tests are queued or running
        expected = first.wait_all()
    finally:
        first.close()
    assert [s for s, _, _ in state["pending"]] == [1, 3]
    again = AsyncTester(cfg, n_envs=3, seed=0)
    try:
        again.load_state_dict(state)
        got = again.wait_all()
    finally:
        again.close()
    assert [(s, p) for s, _, p in got] == [(s, p) for s, _, p in expected]
    strip = lambda r: {k: v for k, v in r.items() if k not in ("seconds", "cpu_seconds")}   # noqa: E731
    assert [strip(r) for _, r, _ in got] == [strip(r) for _, r, _ in expected]


def _scalars(run_dir, name):
    path = Path(run_dir) / "log" / "scalars" / f"{name}.csv"
    return [tuple(float(x) for x in line.split(",")) for line in path.read_text().splitlines()]


def _train(run_dir, *overrides):
    p = subprocess.run([sys.executable, str(ROOT / "recipes" / "train.py"), *TINY, f"run_dir={run_dir}", *overrides],
                       capture_output=True, text=True, env=ENV, timeout=600)
    assert p.returncode == 0, p.stdout[-2000:] + p.stderr[-2000:]
    return p


LEARNER = """
import os, sys
from bbhgg.train import AsyncTester, parse_config
cfg = parse_config({"task": {"name": "FetchPush"}, "method": {"name": "her"}, "hidden": 16})
tester = AsyncTester(cfg, n_envs=1, seed=0)
print(tester._pool.submit(os.getpid).result(), flush=True)   # the worker, initialised
sys.stdin.read()                                             # wait to be killed
"""


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    try:                                    # a zombie (exited, not yet reaped by its new parent) counts as gone
        return Path(f"/proc/{pid}/stat").read_text().split(")")[-1].split()[0] != "Z"
    except FileNotFoundError:
        return False


@pytest.mark.slow
def test_worker_exits_when_its_learner_is_killed():
    """A learner killed with SIGKILL cannot shut its pool down; its worker must not outlive it."""
    learner = subprocess.Popen([sys.executable, "-c", LEARNER], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                               text=True, env=ENV, cwd=ROOT)
    try:
        worker = int(learner.stdout.readline())
        assert worker != learner.pid and _alive(worker)
    finally:
        learner.kill()
        learner.wait()
    deadline = time.monotonic() + 20
    while _alive(worker) and time.monotonic() < deadline:
        time.sleep(0.2)
    orphan = _alive(worker)
    if orphan:
        os.kill(worker, 9)                  # leave no orphan behind, even when failing
    assert not orphan, "the test worker outlived its killed learner"


@pytest.mark.slow
def test_async_recipe_trains_as_the_sync_one_and_resumes(tmp_path):
    train_keys = ("loss/loss_value", "train/success", "train/pool", "counters/env_steps")
    _train(tmp_path / "sync", "cycles=2", "task.epochs=2")
    _train(tmp_path / "async", "cycles=2", "task.epochs=2", "eval_async=true")
    for epochs in (1, 2):                   # the same run, stopped after 2 cycles and resumed
        p = _train(tmp_path / "split", "cycles=2", f"task.epochs={epochs}", "eval_async=true")
    assert "resumed from" in p.stdout
    sync, whole, split = ({k: _scalars(tmp_path / r, k) for k in train_keys + ("test/success", "test/final_distance")}
                          for r in ("sync", "async", "split"))
    for k in train_keys:                    # the tests run elsewhere: training is the same
        assert whole[k] == sync[k], k
    assert [r[0] for r in whole["test/success"]] == [r[0] for r in sync["test/success"]] == [1, 2, 3, 4]
    assert whole == split                   # tests included: their episodes depend on weights and cycle only
    assert (tmp_path / "async" / "best").exists()
    assert len(_scalars(tmp_path / "async", "time/test_cpu")) == 4
    assert len(_scalars(tmp_path / "sync", "test/collision_steps")) == len(_scalars(tmp_path / "async",
                                                                                   "test/collision_steps")) == 4
    for run in ("sync", "async"):           # how each test's episodes ended, logged beside its success
        shares = [_scalars(tmp_path / run, f"test/outcome_{k}") for k in OUTCOMES]
        assert [[r[0] for r in s] for s in shares] == [[1, 2, 3, 4]] * len(OUTCOMES)
        assert [sum(s[i][1] for s in shares) for i in range(4)] == pytest.approx([1.0] * 4)
    assert all(_scalars(tmp_path / "async", f"test/outcome_{k}") == _scalars(tmp_path / "split", f"test/outcome_{k}")
               for k in OUTCOMES)
