"""Hands HGG's exploration goals to the envs at reset."""
from __future__ import annotations

import torch
from tensordict import TensorDictBase
from torchrl.envs import Transform

from bbhgg.hgg.sampler import HGGSampler

__all__ = ["HGGGoalTransform"]


class HGGGoalTransform(Transform):
    """At every reset, replace the reset envs' ``desired_goal`` with HGG's exploration goals.

    The reset envs' ``(achieved_goal, desired_goal)`` are the target pairs of one matching
    (:meth:`HGGSampler.sample`); the chosen goals are written into the reset tensordict and into the base env
    (``set_desired_goal``), so the env's reward and success use them too. This composes with a collector: each
    collector batch of whole episodes starts with one reset, hence one matching per cycle. While
    ``enabled`` is False (e.g. for HER, or after HGG stopped) the env's own goals pass through.

    ``last_targets`` and ``last_goals`` keep the latest reset's targets and goals (None when nothing was
    matched), for the stop rule
    (:meth:`HGGSampler.update_stop`) and for logging.

    Args:
        sampler (HGGSampler): the matching sampler.

    Keyword Args:
        enabled (bool): Defaults to True.

    Examples:
        >>> from bbhgg.envs import make_env
        >>> from bbhgg.hgg import HGGSampler, TrajectoryPool
        >>> from torchrl.envs import TransformedEnv
        >>> sampler = HGGSampler(TrajectoryPool(10), lambda td: torch.zeros(td.shape[0]))
        >>> env = TransformedEnv(make_env("FetchPush", 2, seed=0), HGGGoalTransform(sampler))
        >>> td = env.reset()  # empty pool: the env's goals plus noise
        >>> torch.allclose(td["desired_goal"], torch.as_tensor(env.base_env._goal, dtype=torch.float32))
        True
    """

    def __init__(self, sampler: HGGSampler, *, enabled: bool = True) -> None:
        super().__init__(in_keys=[], out_keys=[])
        self.sampler = sampler
        self.enabled = bool(enabled)
        self.last_targets: torch.Tensor | None = None
        self.last_goals: torch.Tensor | None = None

    def _reset(self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase) -> TensorDictBase:
        if not (self.enabled and self.sampler.active):
            self.last_targets = self.last_goals = None  # nothing matched at this reset
            return tensordict_reset
        n = tensordict_reset.shape[0]
        mask = None if tensordict is None else tensordict.get("_reset", None)
        rows = torch.arange(n) if mask is None else mask.reshape(n).nonzero().squeeze(-1)
        if rows.numel() == 0:
            return tensordict_reset
        targets = tensordict_reset["desired_goal"][rows]
        goals = self.sampler.sample(tensordict_reset["achieved_goal"][rows], targets).to(targets.dtype)
        self.parent.base_env.set_desired_goal(goals, rows.numpy())
        goal = tensordict_reset["desired_goal"].clone()
        goal[rows] = goals
        tensordict_reset.set("desired_goal", goal)
        self.last_targets, self.last_goals = targets, goals
        return tensordict_reset

    def _call(self, next_tensordict: TensorDictBase) -> TensorDictBase:
        return next_tensordict
