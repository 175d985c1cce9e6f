"""Test episodes in a second process while the learner goes on: :class:`AsyncTester`.

With pixels, the 100 test episodes per cycle cost as much as the cycle's collection and updates together
(``docs/benchmarks.md``, training-loop profile). :class:`AsyncTester` runs :func:`~bbhgg.train.evaluate` on a copy
of the policy's weights in one worker process (``concurrent.futures`` over a ``spawn`` context), so on a 2-core
machine the tests of cycle ``c`` overlap the training of cycle ``c + 1``.

A test's episodes depend only on the weights it was given and its step: the worker reseeds its envs with
:func:`eval_seed` before each test, so a resumed run repeats an uninterrupted one, and the tests still queued
at a checkpoint are in :meth:`AsyncTester.state_dict`, to be queued again by :meth:`AsyncTester.load_state_dict`.

The weights cross to the worker as the bytes of a safetensors file, not as tensors. ``concurrent.futures``
pickles a call's arguments in a thread of its own, and torch's pickling of a tensor for another process copies it
into shared memory with a parallel kernel: that thread then keeps an OpenMP thread pool of its own for the rest of
the run. With more OpenMP threads alive than cores, GNU OpenMP makes every worker thread sleep almost at once after
each parallel region, so the learner's two-thread updates, whose regions are short, wake a sleeping thread every
time: on a 2-core host a training cycle's updates on two threads then took longer than on one, from the first test
on (docs/design.md, "Speed").
"""
from __future__ import annotations

import multiprocessing as mp
import os
import threading
import time
from collections import deque
from concurrent.futures import Future, ProcessPoolExecutor
from typing import Any

import numpy as np
import safetensors.torch
import torch

__all__ = ["AsyncTester", "eval_seed"]

_WORKER: dict[str, Any] = {}


def eval_seed(seed: int, step: int) -> int:
    """The env seed of the test at ``step``: a function of the run's test seed and the step only.

    Examples:
        >>> eval_seed(10_000, 4) == eval_seed(10_000, 4) != eval_seed(10_000, 6)
        True
    """
    return int(np.random.SeedSequence([int(seed), int(step)]).generate_state(1, np.uint32)[0])


def _exit_with_parent(parent_pid: int, period: float) -> None:
    """Ends the worker once its learner is gone: a learner killed outright (SIGKILL, the OOM killer, a
    ``pkill`` of the run) never shuts its pool down, and the worker, blocked on its queue, would otherwise stay,
    idle, holding its envs and renderer, until the machine restarts."""
    while True:
        time.sleep(period)
        if os.getppid() != parent_pid:      # re-parented: the learner has died
            os._exit(0)


def _init_worker(cfg, n_envs: int, threads: int, parent_pid: int | None = None) -> None:
    from bbhgg.train.builder import make_agent, make_task_env

    if parent_pid is not None:
        threading.Thread(target=_exit_with_parent, args=(parent_pid, 1.0), daemon=True).start()
    torch.set_num_threads(threads)
    env = make_task_env(cfg, n_envs, 0, nthread=1)
    _WORKER.update(env=env, policy=make_agent(cfg, env).policy)


def _run_test(weights: bytes, seed: int) -> dict[str, float]:
    from bbhgg.train.evaluate import evaluate

    env, policy = _WORKER["env"], _WORKER["policy"]
    t0, c0 = time.perf_counter(), time.process_time()
    policy.load_state_dict(safetensors.torch.load(weights))
    env.set_seed(seed, static_seed=True)
    out = evaluate(env, policy, goal_centres=env.base_env.task.goal_centres)
    return {**out, "seconds": time.perf_counter() - t0, "cpu_seconds": time.process_time() - c0}


class AsyncTester:
    """Runs the per-cycle tests of a run in a worker process, first in, first out.

    The worker builds the run's test envs (``make_task_env(cfg, n_envs, ...)``, one MuJoCo thread) and policy
    once, and ends by itself within a second of its learner's death, however the learner died (a killed run
    resumes with a fresh worker; no idle worker is left behind). Each :meth:`submit` sends the acting policy's
    weights (the normaliser and the actor, a few hundred kB) and returns at once. :meth:`ready` hands back the
    finished tests in the order they were submitted, each with the ``payload`` given at submission (e.g. what a
    "best" checkpoint of that step needs). A result is
    :func:`~bbhgg.train.evaluate`'s dict plus the test's ``seconds`` and the worker's ``cpu_seconds``.

    Args:
        cfg: the run's :class:`~bbhgg.train.config.ExperimentConfig`.
        n_envs: test episodes per test (one simulation each).
        seed: the run's test seed; test ``step`` runs on :func:`eval_seed` ``(seed, step)``.
        threads: torch threads in the worker.

    Examples:
        >>> from bbhgg.train.config import parse_config
        >>> from bbhgg.train.builder import make_agent, make_task_env
        >>> cfg = parse_config({"task": {"name": "FetchPush"}, "method": {"name": "her"}, "hidden": 16})
        >>> policy = make_agent(cfg, make_task_env(cfg, 1, 0)).policy
        >>> tester = AsyncTester(cfg, n_envs=2, seed=10_000)
        >>> tester.submit(1, policy, payload="cycle 1")
        >>> [(step, sorted(out)[:2], payload) for step, out, payload in tester.wait_all()]
        [(1, ['collision_steps', 'contact_steps'], 'cycle 1')]
        >>> tester.close()
    """

    def __init__(self, cfg, n_envs: int, seed: int, *, threads: int = 1) -> None:
        self.seed = int(seed)
        self._pool = ProcessPoolExecutor(1, mp_context=mp.get_context("spawn"), initializer=_init_worker,
                                         initargs=(cfg, int(n_envs), int(threads), os.getpid()))
        self._queue: deque[tuple[int, dict, Any, Future]] = deque()

    def submit(self, step: int, policy: torch.nn.Module | dict, payload: Any = None) -> None:
        """Queue a test of ``policy`` (a module, or its ``state_dict``) for ``step``; returns at once."""
        state = policy.state_dict() if isinstance(policy, torch.nn.Module) else policy
        weights = {k: v.detach().to("cpu", copy=True).contiguous() for k, v in state.items()}
        wire = safetensors.torch.save(weights)      # bytes, not tensors, for the pickling thread (module docstring)
        future = self._pool.submit(_run_test, wire, eval_seed(self.seed, step))
        self._queue.append((int(step), weights, payload, future))

    def ready(self) -> list[tuple[int, dict[str, float], Any]]:
        """The finished tests at the head of the queue, in submission order: ``(step, result, payload)``."""
        out = []
        while self._queue and self._queue[0][3].done():
            step, _, payload, fut = self._queue.popleft()
            out.append((step, fut.result(), payload))
        return out

    def wait_all(self) -> list[tuple[int, dict[str, float], Any]]:
        """Block until every queued test has finished; all of them, in submission order."""
        out = []
        while self._queue:
            step, _, payload, fut = self._queue.popleft()
            out.append((step, fut.result(), payload))
        return out

    def __len__(self) -> int:
        return len(self._queue)

    @property
    def busy(self) -> bool:
        """Is a queued test still running (or waiting) in the worker? False once every queued test has finished."""
        return any(not fut.done() for *_, fut in self._queue)

    def state_dict(self) -> dict:
        """The tests not yet handed back (queued, running or finished), to queue again after a resume."""
        return {"seed": self.seed, "pending": [(step, w, payload) for step, w, payload, _ in self._queue]}

    def load_state_dict(self, state: dict) -> None:
        """Queue again the tests of a :meth:`state_dict` (they repeat exactly: same weights, same seeds)."""
        self.seed = int(state["seed"])
        for step, weights, payload in state["pending"]:
            self.submit(step, weights, payload)

    def close(self) -> None:
        self._pool.shutdown(wait=True, cancel_futures=True)
