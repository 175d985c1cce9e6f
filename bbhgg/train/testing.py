"""The per-cycle tests of a training run and the checkpoints of the tested policies (paper Sec. V).

* A tester (:func:`make_tester`) decides when a cycle is tested (every ``eval_every`` cycles and after the last)
  and runs the test: :class:`InProcessTester` between cycles, :class:`WorkerTester` in an
  :class:`~bbhgg.train.AsyncTester` worker while the next cycle trains. Both hand back the tests finished so far
  as ``(step, result, payload)``, in submission order.
* :class:`RankedTests` ranks the results handed back: ``best`` (the best success of the whole run, checkpoint
  ``best``) and ``reached`` (the first test at the paper's line of the task, :mod:`bbhgg.train.paper`,
  checkpoint ``reached``), and writes those checkpoints.
"""
from __future__ import annotations

from pathlib import Path
from typing import Any, Callable

import numpy as np

from bbhgg.train.async_eval import AsyncTester
from bbhgg.train.checkpoint import save_checkpoint
from bbhgg.train.collect import Generator
from bbhgg.train.evaluate import evaluate
from bbhgg.train.paper import meets_line

__all__ = ["InProcessTester", "WorkerTester", "make_tester", "RankedTests", "result_metrics", "result_summary", "tested_state",
           "tested_payload"]

Arrived = list[tuple[int, dict, Any]]


def result_metrics(test: dict) -> dict:
    """The per-cycle test's figures: success (no criterion, and N = 0, 2, 4), MuJoCo contact steps, steps the
    method's ``collision`` flag was on (the encoder's boxes for Bbox-HGG), final distance, and how the episodes
    ended (``test/outcome_<name>``, ``bbhgg.train.evaluate.episode_outcomes``; an empty one is not logged).

    Examples:
        >>> r = {"success": 1.0, "success_N0": 1.0, "success_N2": 1.0, "success_N4": 1.0, "contact_steps": 0.0,
        ...      "collision_steps": 0.0, "final_distance": 0.01, "outcome_untouched": 0.0, "outcome_knocked": None}
        >>> "test/outcome_untouched" in result_metrics(r), "test/outcome_knocked" in result_metrics(r)
        (True, False)
    """
    return {"test/success": test["success"], **{f"test/success_N{k}": test[f"success_N{k}"] for k in (0, 2, 4)},
            "test/contact_steps": test["contact_steps"], "test/collision_steps": test["collision_steps"],
            "test/final_distance": test["final_distance"],
            **{f"test/{k}": v for k, v in test.items() if k.startswith("outcome_") and v is not None}}


def tested_state(state: dict, result: dict, payload: dict | None, **counters: float) -> dict:
    """What a checkpoint of a tested policy holds: this cycle's ``state`` (a test between cycles: its weights),
    else the worker test's ``payload`` (the weights it tested), its counters updated with ``counters``.

    Examples:
        >>> tested_state({"loss": 1, "rng": 2, "tests": 3}, {"success": 1.0}, None)
        {'loss': 1}
        >>> tested_state({}, {"success": 1.0}, {"loss": 0, "counters": {"cycle": 2}}, best_success=1.0)
        {'loss': 0, 'counters': {'cycle': 2, 'best_success': 1.0}, 'test': {'success': 1.0}}
    """
    if payload is None:
        return {k: v for k, v in state.items() if k not in ("rng", "tests")}
    return {**payload, "counters": {**payload["counters"], **counters}, "test": result}


class _Schedule:
    is_async = False

    def __init__(self, every: int) -> None:
        self.every = int(every)

    def due(self, step: int, total: int) -> bool:
        """Is the policy after cycle ``step`` (counted from 1) tested? Every ``every`` cycles and the last."""
        return step % self.every == 0 or step == total


class InProcessTester(_Schedule):
    """The tests between cycles, in this process: :func:`~bbhgg.train.evaluate` on the test env.

    Args:
        env: the test env (``batch_size=[eval_episodes]``); its base env's generator is the tester's.
        goal_centres: the task's goal centres (``task.goal_centres``), for :func:`~bbhgg.train.evaluate`.
        every (int): test every this many cycles (and after the last one).

    Examples:
        >>> t = InProcessTester(None, None, every=2)
        >>> [s for s in range(1, 8) if t.due(s, total=7)]
        [2, 4, 6, 7]
    """

    def __init__(self, env, goal_centres, every: int) -> None:
        super().__init__(every)
        self.env, self.goal_centres = env, goal_centres

    def run(self, step: int, total: int, policy, payload: Callable[[], Any]) -> tuple[dict | None, Arrived]:
        """Test ``policy`` after cycle ``step`` if due: ``(result or None, [(step, result, None)] or [])``."""
        if not self.due(step, total):
            return None, []
        test = evaluate(self.env, policy, goal_centres=self.goal_centres)
        return test, [(step, test, None)]

    busy = False      # the tests run between cycles: nothing of theirs runs beside the learner

    def rng_state(self) -> dict:
        return self.env.base_env.rng_state()

    def set_rng_state(self, state: dict) -> None:
        self.env.base_env.set_rng_state(state)

    def state_dict(self) -> None:
        return None

    def load_state_dict(self, state) -> None:
        """Nothing queued between cycles."""

    def close(self) -> None:
        """Nothing to release."""


class WorkerTester(_Schedule):
    """The tests in an :class:`~bbhgg.train.AsyncTester` worker while training goes on: a due test is queued with
    the ``payload()`` of its step (what its ``best`` checkpoint holds), the finished ones are handed back (all of
    them after the last cycle). Its generator (``seed``) only keeps the checkpoints' shape.

    Args:
        tester: the :class:`~bbhgg.train.AsyncTester`.
        every (int): test every this many cycles (and after the last one).
        seed (int): the test seed.
    """
    is_async = True

    def __init__(self, tester: AsyncTester, every: int, seed: int) -> None:
        super().__init__(every)
        self.tester, self.generator = tester, Generator(np.random.default_rng(seed))

    def run(self, step: int, total: int, policy, payload: Callable[[], Any]) -> tuple[None, Arrived]:
        if self.due(step, total):
            self.tester.submit(step, policy, payload=payload())
        return None, self.tester.wait_all() if step == total else self.tester.ready()

    @property
    def busy(self) -> bool:
        """Is a test running in the worker (its core taken)?"""
        return self.tester.busy

    def rng_state(self) -> dict:
        return self.generator.rng_state()

    def set_rng_state(self, state: dict) -> None:
        self.generator.set_rng_state(state)

    def state_dict(self) -> dict:
        return self.tester.state_dict()

    def load_state_dict(self, state: dict | None) -> None:
        if state:                        # the tests still queued at the checkpoint, again
            self.tester.load_state_dict(state)

    def close(self) -> None:
        self.tester.close()


def make_tester(cfg, device=None):
    """The run's tester: :class:`WorkerTester` with ``cfg.eval_async``, else :class:`InProcessTester` on a test
    env of ``cfg.eval_episodes`` simulations (its encoder on ``device``); both seeded ``cfg.seed + 10_000``."""
    seed = cfg.seed + 10_000
    if cfg.eval_async:
        return WorkerTester(AsyncTester(cfg, cfg.eval_episodes, seed), cfg.eval_every, seed)
    from bbhgg.train.builder import make_task_env
    env = make_task_env(cfg, cfg.eval_episodes, seed, device=device)
    return InProcessTester(env, env.base_env.task.goal_centres, cfg.eval_every)


class RankedTests:
    """The ranking of the tests handed back and the checkpoints of the tested policies.

    :meth:`observe` takes a cycle's ``(step, result, payload)`` tests, updates ``counters["best_success"]`` and
    ``counters["reached_at"]`` and keeps this cycle's new ``best`` / ``reached``; :meth:`save` writes them
    (``best``: the ``keep_best`` newest records; ``reached``: one) before the cycle's ``latest``, so a kill in
    between redoes the cycle and its test.

    Args:
        run_dir: the run folder.
        line: the paper's line of the task (:func:`~bbhgg.train.paper.reach_line`), or None.
        keep_best (int): ``best`` checkpoints kept.

    Examples:
        >>> r = RankedTests("unused", {0: (0.5, ">=")}, keep_best=1)
        >>> counters = {"best_success": -1.0, "reached_at": None}
        >>> r.observe([(2, {"success": 0.4, "success_N0": 0.6}, None)], counters)
        the test of cycle 2 meets the paper's line {0: (0.5, '>=')}
        >>> counters, r.best[0], r.reached[0]
        ({'best_success': 0.4, 'reached_at': 2}, 2, 2)
    """

    def __init__(self, run_dir: str | Path, line: dict | None, keep_best: int) -> None:
        self.run_dir, self.line, self.keep_best = run_dir, line, max(1, int(keep_best))
        self.best = self.reached = None

    def observe(self, arrived: Arrived, counters: dict, logger=None) -> None:
        """Rank ``arrived``; a worker test (its ``payload`` not None) is logged at its own step with its cost."""
        self.best = self.reached = None
        for step, result, payload in arrived:
            if payload is not None and logger is not None:
                for k, v in {**result_metrics(result), "time/test_wall": result["seconds"],
                             "time/test_cpu": result["cpu_seconds"]}.items():
                    logger.log_scalar(k, v, step=step)
            if (self.line is not None and counters["reached_at"] is None and self.reached is None
                    and meets_line(result, self.line)):
                self.reached = (step, result, payload)
            if result["success"] > counters["best_success"]:
                counters["best_success"] = result["success"]
                self.best = (step, result, payload)
        if self.reached is not None:
            counters["reached_at"] = self.reached[0]
            print(f"the test of cycle {self.reached[0]} meets the paper's line {self.line}", flush=True)

    def save(self, state: dict) -> None:
        """Write this cycle's ``best`` and ``reached`` checkpoints of ``state`` (raises ``CheckpointError``)."""
        if self.best is not None:
            step, result, payload = self.best
            save_checkpoint(self.run_dir, step, tested_state(state, result, payload, best_success=result["success"]),
                            tag="best", keep=self.keep_best)
        if self.reached is not None:
            step, result, payload = self.reached
            save_checkpoint(self.run_dir, step, tested_state(state, result, payload, reached_at=step), tag="reached",
                            keep=1)


def result_summary(arrived: Arrived, is_async: bool) -> str:
    """The progress line's word on the last test handed back (``test -`` for none).

    Examples:
        >>> result_summary([(4, {"success": 0.5, "success_N0": 0.25, "outcome_untouched": 1.0}, {})], True)
        'test 0.50 (N0 0.25, untouched 1.00) of cycle 4'
    """
    if not arrived:
        return "test -"
    step, result, _ = arrived[-1]
    return (f"test {result['success']:.2f} (N0 {result['success_N0']:.2f}, untouched "
            f"{result['outcome_untouched']:.2f})" + (f" of cycle {step}" if is_async else ""))


def tested_payload(cfg, digest, loss, counters: dict, t_start: float, cpu_start: float) -> dict:
    """What a ``best`` checkpoint of a worker's test holds, taken when the test is queued: the config's
    fingerprint, the perception digest, a copy of the loss's weights and the counters with the run's wall-clock
    and CPU seconds so far (since ``t_start`` / ``cpu_start``, the run's ``perf_counter`` / ``process_time``
    origins)."""
    import time
    return {"config": cfg.fingerprint(), "perception": digest,
            "loss": {k: v.detach().clone() for k, v in loss.state_dict().items()},
            "counters": {**counters, "wall_clock": time.perf_counter() - t_start,
                         "cpu_time": time.process_time() - cpu_start}}
