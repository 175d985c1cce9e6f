"""Resume a killed run, or fork a new run from another run's checkpoint: find and load the checkpoint, check it
belongs here (the config's fingerprint, the task, the perception files by content), restore every piece and
hand back the counters.

A resume (``resume=true`` on a run folder with a checkpoint) continues exactly where the run was checkpointed:
the same weights, optimisers, HGG state, replay buffer, queued tests, logs and generators (torch, numpy, Python,
the collector's and the tester's, through their public ``rng_state()`` / ``set_rng_state()``). A fork
(``fork_from=<run folder or checkpoint folder>``) starts a new run from those weights and buffers, with its own
best among its own tests and none of the source's queued tests.
"""
from __future__ import annotations

import json
import random
from pathlib import Path

import numpy as np
import torch

from bbhgg.train.checkpoint import MANIFEST, CheckpointError, load_checkpoint
from bbhgg.train.config import fingerprints_match

__all__ = ["seed_everything", "fresh_counters", "rng_state", "set_rng_state", "restore"]


def seed_everything(seed: int) -> None:
    """Seed Python's, numpy's and torch's global generators."""
    random.seed(seed)
    np.random.seed(seed)
    torch.manual_seed(seed)


def fresh_counters() -> dict:
    """A new run's counters (``reached_at``: the step of the first test at the paper's line).

    Examples:
        >>> fresh_counters()["best_success"], fresh_counters()["cycle"]
        (-1.0, 0)
    """
    return {"cycle": 0, "env_steps": 0, "updates": 0, "episodes": 0, "best_success": -1.0, "wall_clock": 0.0,
            "cpu_time": 0.0, "hgg_stopped_at": None, "reached_at": None, "energy_starved_at": None}


def rng_state(collector, tester) -> dict:
    """Every generator of a run, JSON-serialisable but torch's: the global ones, the collector's
    (``state_dict()``) and the tester's (``rng_state()``).

    Examples:
        >>> from bbhgg.train.collect import Generator
        >>> class C:
        ...     g = Generator(np.random.default_rng(1))
        ...     def state_dict(self): return {"env": json.dumps(self.g.rng_state())}
        ...     def load_state_dict(self, s): self.g.set_rng_state(json.loads(s["env"]))
        >>> c, t = C(), Generator(np.random.default_rng(2))
        >>> seed_everything(0)
        >>> s = rng_state(c, t); a = (torch.rand(1).item(), np.random.rand(), random.random(), c.g.rng.random(), t.rng.random())
        >>> set_rng_state(s, c, t)
        >>> (torch.rand(1).item(), np.random.rand(), random.random(), c.g.rng.random(), t.rng.random()) == a
        True

    numpy's global generator is kept by its key only (the checkpoints' format): it is restored exactly when saved
    at the start of a block of 624 draws (e.g. right after a seed), else it goes on from the next block. Nothing
    in bbhgg draws from it: the envs, the collector and the tester have their own generators.
    """
    return {"torch": torch.get_rng_state(), "numpy": np.random.get_state()[1].tolist(), "python": random.getstate()[1],
            "collector": collector.state_dict(), "tester": json.dumps(tester.rng_state())}


def set_rng_state(state: dict, collector, tester, **collector_extra) -> None:
    """Restore a :func:`rng_state` (also the list ``"envs"`` of older checkpoints: collector env, tester,
    collector targets). ``collector_extra`` goes to the collector's ``load_state_dict`` with its generators."""
    torch.set_rng_state(state["torch"])
    np.random.set_state(("MT19937", np.asarray(state["numpy"], dtype=np.uint32), 624, 0, 0.0))
    random.setstate((3, tuple(state["python"]), None))
    if "envs" in state:
        env, test, targets = state["envs"]
        collector_state, tester_state = {"env": env, "targets": targets}, test
    else:
        collector_state, tester_state = state["collector"], state["tester"]
    collector.load_state_dict({**collector_state, **collector_extra})
    tester.set_rng_state(json.loads(tester_state))


def _load(cfg, run_dir: Path, resuming: bool, fork_from) -> tuple[dict, Path]:
    """The checkpoint to start from: ``run_dir``'s latest (a resume), else ``cfg.fork_from``: a checkpoint folder
    (it holds a manifest) or a run folder's latest. Every refusal is a ``SystemExit`` with one line."""
    source = run_dir if resuming else Path(fork_from)
    one_folder = not resuming and (source / MANIFEST).exists()
    try:
        state, folder = load_checkpoint(source.parent, source.name) if one_folder else load_checkpoint(source)
    except CheckpointError as e:
        raise SystemExit(f"cannot {'resume' if resuming else 'fork'} {source}: {e}") from None
    if resuming and not fingerprints_match(state["config"], cfg.fingerprint()):
        raise SystemExit(f"{run_dir} holds a checkpoint of another config; use another run_dir or resume=false.\n"
                         f"checkpoint: {state['config']}\nthis run:   {cfg.fingerprint()}")
    if not resuming and state["config"]["task"]["name"] != cfg.task.name:
        raise SystemExit(f"cannot fork {folder}: it is a {state['config']['task']['name']} run, this is {cfg.task.name}")
    return state, folder


def restore(cfg, run_dir: str | Path, resuming: bool, digest, *, learner, sync_policy, sampler, schedule, rb,
            collector, tester, fork_from: str | Path | None = None) -> tuple[dict, dict]:
    """Resume (``resuming``) or fork (``fork_from``) into the run's pieces, or nothing.

    Args:
        cfg: the run's :class:`~bbhgg.train.config.ExperimentConfig`.
        run_dir: the run folder.
        resuming (bool): the run folder holds a run to resume (:meth:`~bbhgg.train.run_folder.RunFolder.prepare`).
        digest: this run's perception digest (:func:`~bbhgg.train.builder.perception_digest`), checked against
            the checkpoint's by content.

    Keyword Args:
        learner: the :class:`~bbhgg.train.learner.Learner` (the loss, the optimisers, its counters).
        sync_policy: brings the acting policy to the learner's weights (a CPU copy acting for collector workers:
            :func:`~bbhgg.train.builder.make_acting_policy`).
        sampler: the :class:`~bbhgg.hgg.HGGSampler` (its state and ``value_weight``).
        schedule: the :class:`~bbhgg.train.schedules.PenaltySchedule`.
        rb: the :class:`~bbhgg.replay.HindsightReplayBuffer` (the checkpoint's ``replay`` folder, if any).
        collector: the collector (:mod:`bbhgg.train.collect`): its generators, and the frames collected so far.
        tester: the tester (:mod:`bbhgg.train.testing`): its generator and (a resume) the tests still queued.
        fork_from: the fork's source (defaults to ``cfg.fork_from``).

    Returns:
        ``(counters, logs)``: the counters to continue from (:func:`fresh_counters` when there is nothing to
        restore) and the log lengths to cut the logs back to (``{}`` unless resuming).
    """
    from bbhgg.train.builder import check_perception_digest

    counters = fresh_counters()
    fork_from = cfg.fork_from if fork_from is None else fork_from
    if not (resuming or fork_from):
        return counters, {}
    run_dir = Path(run_dir)
    state, folder = _load(cfg, run_dir, resuming, fork_from)
    try:                                    # the encoder and index files by content, not only by path
        check_perception_digest(state.get("perception"), digest, run_dir)
    except ValueError as e:
        raise SystemExit(str(e)) from None
    if not resuming and getattr(learner, "average", None) is not None and "actor_average" not in state:
        state = {**state, "actor_average": learner.average.state_dict()}   # a fork's average starts at the fork
    learner.load_state_dict(state)          # the loss, both optimisers, the learner's counters (and its average)
    sync_policy()                           # the acting policy: a copy on the CPU of a learner elsewhere
    sampler.load_state_dict(state["sampler"])
    sampler.value_weight = state["value_weight"]
    counters.update(state["counters"])
    if not resuming:                        # a fork: its own best among its own tests, none of the source's queued
        counters["best_success"] = -1.0
        counters["reached_at"] = None
        counters.pop("best_average_success", None)   # the average's ranking starts afresh too
        counters.pop("reached_average_at", None)
        state["tests"] = None
    if cfg.method.hgg and not sampler.active and counters["hgg_stopped_at"] is None:   # a checkpoint from before
        counters["hgg_stopped_at"] = counters["cycle"] - 1                            # the counter: stopped by now
    set_rng_state(state["rng"], collector, tester, frames=counters["env_steps"])
    try:                                    # the tests still queued at the checkpoint, again
        tester.load_state_dict(state.get("tests"))
    except ValueError as e:
        raise SystemExit(f"cannot resume from {folder}: {e}") from None
    if (folder / "replay").exists():        # no pickle; load_checkpoint checked every file against the manifest
        try:
            rb.load_from(folder / "replay", verify=False)
        except ValueError as e:
            raise SystemExit(f"cannot {'resume' if resuming else 'fork'} from {folder}: {e}") from None
    schedule.load_state_dict({"hgg_stopped_at": counters["hgg_stopped_at"]})
    print(f"{'resumed' if resuming else 'forked'} from {folder} at cycle {counters['cycle']} ({counters['env_steps']} "
          f"env steps, replay {rb.n_episodes} episodes)", flush=True)
    return counters, state.get("logs") if resuming else {}
