"""The per-cycle tests of a training run and the checkpoints of the tested policies (paper Sec. V).

* A tester (:func:`make_tester`) decides when a cycle is tested (every ``eval_every`` cycles and after the last)
  and runs the test: :class:`InProcessTester` between cycles, :class:`WorkerTester` in an
  :class:`~bbhgg.train.AsyncTester` worker while the next cycle trains. Both hand back the tests finished so far
  as ``(step, result, payload)``, in submission order.
* :class:`RankedTests` ranks the results handed back: ``best`` (the best success of the whole run, checkpoint
  ``best``) and ``reached`` (the first test at the paper's line of the task, :mod:`bbhgg.train.paper`,
  checkpoint ``reached``), and writes those checkpoints.
* With an average of the actor (``average_cycles``, :class:`~bbhgg.train.averaging.ActorAverage`), every due test
  also tests the average on the same episodes; its results carry ``"policy": "average"`` and a second
  :class:`RankedTests` (``policy="average"``) ranks them: logs ``test_average/``, checkpoints ``best_average`` and
  ``reached_average``, counters ``best_average_success`` and ``reached_average_at``.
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

__all__ = ["POLICIES", "InProcessTester", "WorkerTester", "make_tester", "RankedTests", "result_metrics", "result_summary",
           "tested_state", "tested_payload"]

Arrived = list[tuple[int, dict, Any]]
#: The policies a run may test: the live actor, and the average of the actor (``average_cycles`` > 0).
POLICIES = ("live", "average")
#: Per policy: the logs' prefix, the checkpoints' tag suffix and the counters' infix.
_NAMES = {"live": ("test", "", ""), "average": ("test_average", "_average", "_average")}


def _policy(result: dict) -> str:
    return result.get("policy", "live")


def result_metrics(test: dict, prefix: str = "test") -> dict:
    """The per-cycle test's figures: success (no criterion, and N = 0, 2, 4), MuJoCo contact steps, steps the
    method's ``collision`` flag was on (the encoder's boxes for Bbox-HGG), final distance, and how the episodes
    ended (``test/outcome_<name>``, ``bbhgg.train.evaluate.episode_outcomes``; an empty one is not logged), under
    ``prefix`` (``test_average`` for the actor's average).

    Examples:
        >>> r = {"success": 1.0, "success_N0": 1.0, "success_N2": 1.0, "success_N4": 1.0, "contact_steps": 0.0,
        ...      "collision_steps": 0.0, "final_distance": 0.01, "outcome_untouched": 0.0, "outcome_knocked": None}
        >>> "test/outcome_untouched" in result_metrics(r), "test/outcome_knocked" in result_metrics(r)
        (True, False)
        >>> sorted(result_metrics(r, "test_average"))[0]
        'test_average/collision_steps'
    """
    p = prefix
    return {f"{p}/success": test["success"], **{f"{p}/success_N{k}": test[f"success_N{k}"] for k in (0, 2, 4)},
            f"{p}/contact_steps": test["contact_steps"], f"{p}/collision_steps": test["collision_steps"],
            f"{p}/final_distance": test["final_distance"],
            **{f"{p}/{k}": v for k, v in test.items() if k.startswith("outcome_") and v is not None}}


def tested_state(state: dict, result: dict, payload: dict | None, **counters: float) -> dict:
    """What a checkpoint of a tested policy holds: this cycle's ``state`` (a test between cycles: its weights),
    else the worker test's ``payload`` (the weights it tested), its counters updated with ``counters``; a test of
    the actor's average adds ``"tested": "average"`` (what :func:`~bbhgg.train.builder.restore_run` then loads).

    Examples:
        >>> tested_state({"loss": 1, "rng": 2, "tests": 3}, {"success": 1.0}, None)
        {'loss': 1}
        >>> tested_state({}, {"success": 1.0}, {"loss": 0, "counters": {"cycle": 2}}, best_success=1.0)
        {'loss': 0, 'counters': {'cycle': 2, 'best_success': 1.0}, 'test': {'success': 1.0}}
        >>> tested_state({"loss": 1}, {"success": 1.0, "policy": "average"}, None)
        {'loss': 1, 'tested': 'average'}
    """
    if payload is None:
        out = {k: v for k, v in state.items() if k not in ("rng", "tests")}
    else:
        out = {**payload, "counters": {**payload["counters"], **counters}, "test": result}
    if _policy(result) != "live":
        out["tested"] = _policy(result)
    return out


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

    def run(self, step: int, total: int, policy, payload: Callable[[], Any], average=None) -> tuple[dict | None, Arrived]:
        """Test ``policy`` after cycle ``step`` if due: ``(result or None, [(step, result, None)] or [])``; with
        ``average`` (the actor's average's policy), test it too, on the same episodes (the env's generator is set
        back for it, then left where the first test left it), its result second, with ``"policy": "average"``."""
        if not self.due(step, total):
            return None, []
        before = self.env.base_env.rng_state() if average is not None else None
        test = evaluate(self.env, policy, goal_centres=self.goal_centres)
        arrived = [(step, test, None)]
        if average is not None:
            after = self.env.base_env.rng_state()
            self.env.base_env.set_rng_state(before)
            arrived.append((step, {**evaluate(self.env, average, goal_centres=self.goal_centres), "policy": "average"},
                            None))
            self.env.base_env.set_rng_state(after)
        return test, arrived

    busy = False      # the tests run between cycles: nothing of theirs runs beside the learner

    def rng_state(self) -> dict:
        return self.env.base_env.rng_state()

    def set_rng_state(self, state: dict) -> None:
        self.env.base_env.set_rng_state(state)

    def state_dict(self) -> None:
        return None

    def load_state_dict(self, state) -> None:
        """Nothing queued between cycles; a worker's checkpoint that still holds queued tests is refused
        (``ValueError``), so that no test is lost when a run resumes with ``eval_async=false``."""
        pending = (state or {}).get("pending") or []
        if pending:
            steps = ", ".join(str(step) for step in sorted({step for step, *_ in pending}))   # live and average
            raise ValueError(f"it holds {len(pending)} test(s) queued for a test worker (cycle {steps}), which an "
                             f"in-process tester cannot run: resume with eval_async=true")

    def close(self) -> None:
        """Nothing to release."""


_AVERAGE = "average_of"    # a queued test of the actor's average: its payload is {_AVERAGE: the step's payload}


class WorkerTester(_Schedule):
    """The tests in an :class:`~bbhgg.train.AsyncTester` worker while training goes on: a due test is queued with
    the ``payload()`` of its step (what its ``best`` checkpoint holds), the finished ones are handed back (all of
    them after the last cycle). Its generator (``seed``) only keeps the checkpoints' shape. With ``average`` (the
    actor's average's policy) a due step queues a second test of it, on the same episodes (the worker reseeds per
    step), handed back after the first with ``"policy": "average"``.

    Args:
        tester: the :class:`~bbhgg.train.AsyncTester`.
        every (int): test every this many cycles (and after the last one).
        seed (int): the test seed.
    """
    is_async = True

    def __init__(self, tester: AsyncTester, every: int, seed: int) -> None:
        super().__init__(every)
        self.tester, self.generator = tester, Generator(np.random.default_rng(seed))

    def run(self, step: int, total: int, policy, payload: Callable[[], Any], average=None) -> tuple[None, Arrived]:
        if self.due(step, total):
            held = payload()
            self.tester.submit(step, policy, payload=held)
            if average is not None:
                self.tester.submit(step, average, payload={_AVERAGE: held})
        done = self.tester.wait_all() if step == total else self.tester.ready()
        return None, [(s, {**r, "policy": "average"}, p[_AVERAGE]) if isinstance(p, dict) and set(p) == {_AVERAGE}
                      else (s, r, p) for s, r, p in done]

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

    :meth:`observe` takes a cycle's ``(step, result, payload)`` tests of its ``policy``, logs them, updates
    ``counters["best_success"]`` and ``counters["reached_at"]`` and keeps this cycle's new ``best`` / ``reached``;
    :meth:`save` writes them (``best``: the ``keep_best`` newest records; ``reached``: one) before the cycle's
    ``latest``, so a kill in between redoes the cycle and its test. For ``policy="average"`` the logs are
    ``test_average/``, the tags ``best_average`` / ``reached_average``, the counters ``best_average_success`` /
    ``reached_average_at``.

    Args:
        run_dir: the run folder.
        line: the paper's line of the task (:func:`~bbhgg.train.paper.reach_line`), or None.
        keep_best (int): ``best`` checkpoints kept.
        policy (str): the tests it ranks (:data:`POLICIES`): ``"live"`` (the actor) or ``"average"``.

    Examples:
        >>> r = RankedTests("unused", {0: (0.5, ">=")}, keep_best=1)
        >>> counters = {"best_success": -1.0, "reached_at": None}
        >>> r.observe([(2, {"success": 0.4, "success_N0": 0.6}, None)], counters)
        the test of cycle 2 meets the paper's line {0: (0.5, '>=')}
        >>> counters, r.best[0], r.reached[0]
        ({'best_success': 0.4, 'reached_at': 2}, 2, 2)
    """

    def __init__(self, run_dir: str | Path, line: dict | None, keep_best: int, policy: str = "live") -> None:
        if policy not in POLICIES:
            raise ValueError(f"policy must be one of {POLICIES}, got {policy!r}")
        self.run_dir, self.line, self.keep_best, self.policy = run_dir, line, max(1, int(keep_best)), policy
        self.prefix, suffix, infix = _NAMES[policy]
        self.best_tag, self.reached_tag = f"best{suffix}", f"reached{suffix}"
        self.best_key, self.reached_key = f"best{infix}_success", f"reached{infix}_at"
        self.best = self.reached = None

    def observe(self, arrived: Arrived, counters: dict, logger=None) -> None:
        """Rank the tests of ``arrived`` of this ranking's policy and log them (with ``logger``) at their own
        step; a worker's test (its ``payload`` not None) with its cost (``time/test_wall``, ``time/test_cpu``; the
        average's ``time/test_average_wall``, ...)."""
        self.best = self.reached = None
        counters.setdefault(self.best_key, -1.0)
        counters.setdefault(self.reached_key, None)
        for step, result, payload in arrived:
            if _policy(result) != self.policy:
                continue
            if logger is not None:
                cost = self.prefix.replace("test", "time/test")
                logged = {**result_metrics(result, self.prefix),
                          **({f"{cost}_wall": result["seconds"], f"{cost}_cpu": result["cpu_seconds"]}
                             if payload is not None else {})}
                for k, v in logged.items():
                    logger.log_scalar(k, v, step=step)
            if (self.line is not None and counters[self.reached_key] is None and self.reached is None
                    and meets_line(result, self.line)):
                self.reached = (step, result, payload)
            if result["success"] > counters[self.best_key]:
                counters[self.best_key] = result["success"]
                self.best = (step, result, payload)
        if self.reached is not None:
            counters[self.reached_key] = self.reached[0]
            which = "" if self.policy == "live" else f" of the {self.policy} actor"
            print(f"the test{which} of cycle {self.reached[0]} meets the paper's line {self.line}", flush=True)

    def save(self, state: dict) -> None:
        """Write this cycle's ``best`` and ``reached`` checkpoints of ``state`` (raises ``CheckpointError``)."""
        if self.best is not None:
            step, result, payload = self.best
            save_checkpoint(self.run_dir, step, tested_state(state, result, payload, **{self.best_key: result["success"]}),
                            tag=self.best_tag, keep=self.keep_best)
        if self.reached is not None:
            step, result, payload = self.reached
            save_checkpoint(self.run_dir, step, tested_state(state, result, payload, **{self.reached_key: step}),
                            tag=self.reached_tag, keep=1)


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


def tested_payload(cfg, digest, loss, counters: dict, t_start: float, cpu_start: float, average=None) -> dict:
    """What a ``best`` checkpoint of a worker's test holds, taken when the test is queued: the config's
    fingerprint, the perception digest, a copy of the loss's weights (and of the actor's ``average``,
    :class:`~bbhgg.train.averaging.ActorAverage`, if the run keeps one) and the counters with the run's wall-clock
    and CPU seconds so far (since ``t_start`` / ``cpu_start``, the run's ``perf_counter`` / ``process_time``
    origins)."""
    import time
    return {"config": cfg.fingerprint(), "perception": digest,
            "loss": {k: v.detach().clone() for k, v in loss.state_dict().items()},
            **({"actor_average": average.state_dict()} if average is not None else {}),
            "counters": {**counters, "wall_clock": time.perf_counter() - t_start,
                         "cpu_time": time.process_time() - cpu_start}}
