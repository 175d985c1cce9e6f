"""AsyncTester: tests in a worker process give what the same test here gives, in order, and survive a resume;
``eval_async=true`` trains exactly as the synchronous recipe and logs a test for the same cycles."""
from __future__ import annotations

import os
import subprocess
import sys
import time
from concurrent.futures import Future
from pathlib import Path

import pytest
import safetensors.torch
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


class _RecordingPool:
    """Stands for the worker pool: records what a submit would pickle, runs nothing."""

    def __init__(self, *args, **kwargs):
        self.calls = []

    def submit(self, fn, *args):
        self.calls.append((fn, args))
        return Future()


def test_submit_hands_the_worker_no_tensor_to_pickle(monkeypatch, setup):
    """concurrent.futures pickles a call's arguments in a thread of its own; a tensor pickled there runs a torch
    kernel (the copy to shared memory) and leaves that thread an OpenMP pool, which makes the learner's own OpenMP
    threads sleep after every parallel region (bbhgg/train/async_eval.py). So no tensor may reach the pickler."""
    from multiprocessing.reduction import ForkingPickler

    from bbhgg.train import async_eval

    cfg, _, (p0, _) = setup
    monkeypatch.setattr(async_eval, "ProcessPoolExecutor", _RecordingPool)
    tester = AsyncTester(cfg, n_envs=3, seed=1)
    tester.submit(2, p0)
    (fn, args), = tester._pool.calls

    def refuse(obj):
        raise AssertionError(f"a {type(obj).__name__} would be pickled for the worker")

    for cls in [torch.Tensor, torch.nn.Parameter, torch.UntypedStorage, torch.TypedStorage]:
        monkeypatch.setitem(ForkingPickler._extra_reducers, cls, refuse)
    ForkingPickler.dumps(args)
    assert isinstance(args[0], bytes)
    sent = safetensors.torch.load(args[0])            # what the worker loads: the policy's weights, bit for bit
    assert sent.keys() == p0.state_dict().keys()
    assert all(torch.equal(sent[k], v) for k, v in p0.state_dict().items())
    assert tester.state_dict()["pending"][0][1].keys() == sent.keys()    # a checkpoint keeps tensors


LEARNER = """
import os, sys, threading, torch
from bbhgg.train import AsyncTester, parse_config
from bbhgg.train.builder import make_agent, make_task_env

def others():       # OS threads that are not Python threads: torch's OpenMP workers, MuJoCo's
    return len(os.listdir("/proc/self/task")) - threading.active_count()

torch.set_num_threads(2)
torch.ones(100_000).add_(1)                     # the main thread's OpenMP pool
# layers of 256 x 256: above the size from which torch copies a tensor with a parallel kernel
cfg = parse_config({"task": {"name": "FetchPush"}, "method": {"name": "her"}, "hidden": 256})
policy = make_agent(cfg, make_task_env(cfg, 1, 0)).policy
before = others()
tester = AsyncTester(cfg, n_envs=1, seed=0)
tester.submit(1, policy)
tester.submit(2, policy)
tester.wait_all()
tester_grown = others() - before
before = others()                               # the control: tensors handed to the same pool as they are
tester._pool.submit(len, {"w": torch.randn(256, 256)}).result()
print(others() - before, tester_grown, flush=True)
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
def test_the_worker_leaves_the_learner_no_openmp_pool_and_exits_when_the_learner_is_killed():
    """Two checks on one learner process (one worker start, for the suite's time).

    No extra OpenMP pool, counted as OS threads: tests through AsyncTester add none to the learner's process, where a
    dict of tensors handed to the same pool (the control) adds one (module docstring of bbhgg.train.async_eval).
    No orphan: a learner killed with SIGKILL cannot shut its pool down; its worker must not outlive it."""
    env = {k: v for k, v in ENV.items() if k != "OMP_NUM_THREADS"}    # OpenMP's default: one thread per core
    learner = subprocess.Popen([sys.executable, "-c", LEARNER], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                               text=True, env=env, cwd=ROOT)
    try:
        grown, tester_grown = map(int, learner.stdout.readline().split())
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
    if (os.cpu_count() or 1) >= 2:          # on one core OpenMP starts no second thread: nothing to count
        assert tester_grown == 0, "tests through AsyncTester left the learner an OpenMP pool in another thread"
        assert grown >= 1, "the control no longer shows the extra pool: the count cannot tell anything here"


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
