"""Collection of a training cycle: one episode per env, stacked ``[episodes, T]`` (paper Sec. III-C).

One interface, two implementations (:func:`make_collector`):

* :class:`LocalCollector` (``collector_workers = 1``): the batched env of this process rolls out one episode in
  each of its simulations; HGG's goals come from the env's :class:`~bbhgg.transforms.HGGGoalTransform` at reset.
* :class:`WorkerCollector` (``collector_workers = k > 1``): TorchRL's ``MultiSyncCollector`` over ``k`` worker
  processes; this process draws the target pairs, matches them (HGG) and hands starts and goals to the workers
  through an :class:`~bbhgg.transforms.AssignmentTable` before every batch.

Both have ``collect(warm) -> TensorDict [episodes, T]``, ``update_policy_weights()``, ``shutdown()`` and
``state_dict()`` / ``load_state_dict()`` for their generators (JSON-serialisable), so a resumed run repeats the
starts and goals of an uninterrupted one.
"""
from __future__ import annotations

import json

import numpy as np
import torch
from torchrl.collectors import MultiSyncCollector

from bbhgg.graph import UNREACHABLE
from bbhgg.hgg import HGGSampler

__all__ = ["Generator", "LocalCollector", "WorkerCollector", "make_collector", "hgg_value_weight", "hgg_goal_metrics"]


class Generator:
    """A numpy generator with the env's accessors (``rng``, ``rng_state()``, ``set_rng_state()``).

    Examples:
        >>> import numpy as np
        >>> g = Generator(np.random.default_rng(0))
        >>> s = g.rng_state(); a = g.rng.random()
        >>> g.set_rng_state(s); g.rng.random() == a
        True
    """

    def __init__(self, rng: np.random.Generator) -> None:
        self._rng = rng

    @property
    def rng(self) -> np.random.Generator:
        return self._rng

    def rng_state(self) -> dict:
        return self._rng.bit_generator.state

    def set_rng_state(self, state: dict) -> None:
        self._rng.bit_generator.state = state


class LocalCollector:
    """The in-process collector: ``env.rollout`` of one episode per simulation, with ``random_policy`` while
    ``warm`` (the warm-up steps) else ``explore``.

    Args:
        env: the batched training env (``batch_size=[episodes]``), its goals set at reset.
        explore: the exploring policy.
        random_policy: the warm-up policy.
        horizon (int): steps per episode.
        on_step (callable, optional): called with no argument after every step (e.g.
            :meth:`~bbhgg.train.threads.IdleCoreThreads.apply`).

    Examples:
        >>> from bbhgg.train.config import parse_config
        >>> from bbhgg.train.builder import make_task_env
        >>> from torchrl.envs.utils import RandomPolicy
        >>> cfg = parse_config({"task": {"name": "FetchPush"}, "method": {"name": "her"}})
        >>> env = make_task_env(cfg, 2, 0)
        >>> c = LocalCollector(env, RandomPolicy(env.action_spec), RandomPolicy(env.action_spec), env.base_env.horizon)
        >>> c.collect(warm=True).batch_size == (2, env.base_env.horizon)
        True
    """

    def __init__(self, env, explore, random_policy, horizon: int, on_step=None) -> None:
        self.env, self.explore, self.random_policy, self.horizon = env, explore, random_policy, int(horizon)
        self._callback = None if on_step is None else (lambda env, td: on_step())

    def collect(self, warm: bool):
        with torch.no_grad():
            return self.env.rollout(self.horizon, self.random_policy if warm else self.explore, self._callback,
                                    auto_reset=True, break_when_any_done=False)   # [episodes, T]

    def update_policy_weights(self) -> None:
        """Nothing to do: the envs act with the policy object itself."""

    def shutdown(self) -> None:
        """Nothing to release."""

    def state_dict(self) -> dict:
        return {"env": json.dumps(self.env.base_env.rng_state())}

    def load_state_dict(self, state: dict) -> None:
        self.env.base_env.set_rng_state(json.loads(state["env"]))


class WorkerCollector:
    """The multi-process collector: TorchRL's ``MultiSyncCollector`` over ``workers`` processes, each with a
    batched env of ``episodes // workers`` simulations, reset at every batch to the starts and goals this process
    writes to a shared :class:`~bbhgg.transforms.AssignmentTable`.

    Before each batch: ``episodes`` start/target pairs from ``base_env.sample_start_goal`` on this collector's own
    generator, HGG's goals for them (:meth:`~bbhgg.transforms.HGGGoalTransform.match` of the training env's goal
    transform, as its reset would), and a batch seed the workers reseed
    their envs and noise from. The ``MultiSyncCollector`` starts at the first :meth:`collect`, with
    ``init_random_frames`` the warm-up steps left (``warmup_steps`` less the frames of :meth:`load_state_dict`):
    ``warm`` is the workers' business.

    Args:
        cfg: the run's :class:`~bbhgg.train.config.ExperimentConfig` (``episodes``, ``collector_workers``,
            ``seed``, ``warmup_steps``, ``method.hgg``).
        base_env: this process's base env (its task and ``sample_start_goal``).
        explore: the exploring policy (sent to the workers).
        hgg_goals: the training env's :class:`~bbhgg.transforms.HGGGoalTransform` (its sampler and last goals).
        horizon (int): steps per episode.
    """

    def __init__(self, cfg, base_env, explore, hgg_goals, horizon: int) -> None:
        from bbhgg.train.builder import WorkerEnvFactory
        from bbhgg.transforms import AssignmentTable

        self.cfg, self.base_env, self.explore, self.hgg_goals, self.horizon = cfg, base_env, explore, hgg_goals, horizon
        self.targets = Generator(np.random.default_rng([cfg.seed, 7]))   # the target pairs drawn here
        self.table = AssignmentTable(cfg.episodes)
        n_local = cfg.episodes // cfg.collector_workers
        self.factories = [WorkerEnvFactory(cfg, n_local, cfg.seed + 1000 * (i + 1), self.table.path, cfg.episodes,
                                           i * n_local) for i in range(cfg.collector_workers)]
        self.frames = 0
        self._collector = self._batches = None

    def collect(self, warm: bool):
        cfg = self.cfg
        if self._collector is None:
            self._collector = MultiSyncCollector(
                self.factories, self.explore, frames_per_batch=cfg.episodes * self.horizon, total_frames=-1,
                reset_at_each_iter=True, cat_results="stack",
                init_random_frames=max(0, cfg.warmup_steps - self.frames))
            self._batches = iter(self._collector)
        xy, targets = self.base_env.sample_start_goal(cfg.episodes, self.targets.rng)
        ag0 = torch.as_tensor(np.c_[xy, np.full(len(xy), self.base_env.task.puck_z)], dtype=torch.float32)
        goals = self.hgg_goals.match(ag0, torch.as_tensor(targets, dtype=torch.float32))   # as a reset would
        # the batch seed: the workers reseed their envs and noise from it, so a resumed run repeats this one
        self.table.write(xy, goals, seed=int(self.targets.rng.integers(2 ** 31)))
        batch = next(self._batches).reshape(cfg.episodes, self.horizon)   # [workers, n_local, T] -> [episodes, T]
        self.frames += batch.numel()
        return batch

    def update_policy_weights(self) -> None:
        if self._collector is not None:
            self._collector.update_policy_weights_()   # the workers act with the new policy

    def shutdown(self) -> None:
        if self._collector is not None:
            self._collector.shutdown()
        self.table.close()

    def state_dict(self) -> dict:
        return {"env": json.dumps(self.base_env.rng_state()), "targets": json.dumps(self.targets.rng_state()),
                "frames": self.frames}

    def load_state_dict(self, state: dict) -> None:
        self.base_env.set_rng_state(json.loads(state["env"]))
        if "targets" in state:
            self.targets.set_rng_state(json.loads(state["targets"]))
        self.frames = int(state.get("frames", self.frames))


def make_collector(cfg, env, explore, random_policy, hgg_goals, on_step=None):
    """The run's collector: :class:`LocalCollector` for ``cfg.collector_workers == 1`` (``on_step`` after every
    step), else :class:`WorkerCollector`. ``env`` is the training env (a ``TransformedEnv`` over the batched base
    env)."""
    horizon = env.base_env.horizon
    if cfg.collector_workers > 1:
        return WorkerCollector(cfg, env.base_env, explore, hgg_goals, horizon)
    return LocalCollector(env, explore, random_policy, horizon, on_step=on_step)


def hgg_value_weight(sampler: HGGSampler, base_env, episodes: int, *, gamma: float, lipschitz: float) -> float:
    """The authors' scaling of HGG's value term: ``max_dis`` over about 1000 start/target pairs of the task
    (``1000 // episodes`` resets of ``base_env``, in ``sampler.distance``; unreachable pairs left out), turned into
    :meth:`HGGSampler.default_value_weight`."""
    pairs = [base_env.reset() for _ in range(max(1, 1000 // episodes))]
    d = torch.cat([torch.as_tensor(sampler.distance(p["achieved_goal"].double(), p["desired_goal"].double()))
                   for p in pairs])
    max_dis = float(d[d < UNREACHABLE].max()) if (d < UNREACHABLE).any() else 1.0
    return HGGSampler.default_value_weight(max_dis, gamma=gamma, lipschitz=lipschitz)


def hgg_goal_metrics(hgg_goals) -> dict[str, float]:
    """How far HGG's last exploration goals lie from their targets: ``train/hgg_goal_to_target`` (Euclidean mean;
    0 without HGG goals) and ``train/hgg_goal_distance`` (the mean in the sampler's own distance, the graph's round
    the obstacles, over the reachable pairs; only with HGG goals).

    Examples:
        >>> from types import SimpleNamespace
        >>> g = SimpleNamespace(last_goals=torch.zeros(2, 3), last_targets=torch.ones(2, 3),
        ...                     sampler=SimpleNamespace(distance=lambda a, b: (a - b).norm(dim=-1)))
        >>> {k: round(v, 3) for k, v in hgg_goal_metrics(g).items()}
        {'train/hgg_goal_to_target': 1.732, 'train/hgg_goal_distance': 1.732}
    """
    goals, targets = hgg_goals.last_goals, hgg_goals.last_targets
    if goals is None:
        return {"train/hgg_goal_to_target": 0.0}
    d = torch.as_tensor(hgg_goals.sampler.distance(goals.double(), targets.double()))
    finite = d < UNREACHABLE
    return {"train/hgg_goal_to_target": float((goals - targets).norm(dim=-1).mean()),
            "train/hgg_goal_distance": float(d[finite].mean()) if finite.any() else float("nan")}
