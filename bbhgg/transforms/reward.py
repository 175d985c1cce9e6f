"""The multi-objective sparse reward of eq. 14: 0 at the goal, -1 elsewhere, ``eta`` on a collision."""
from __future__ import annotations

import math
from collections.abc import Sequence

import torch
from tensordict import TensorDictBase
from tensordict.utils import NestedKey
from torchrl.data import Composite, TensorSpec, Unbounded
from torchrl.envs import Transform

from bbhgg.geometry import boxes_overlap

__all__ = ["CollisionPenaltyReward", "collision_penalty_reward"]


def collision_penalty_reward(achieved_goal: torch.Tensor, desired_goal: torch.Tensor, collision: torch.Tensor, *,
                             eta: float, distance_threshold: float = 0.05) -> torch.Tensor:
    """Eq. 14 on tensors: ``eta`` where ``collision``, else 0 within ``distance_threshold`` of the goal, else -1.

    A collision *replaces* the goal reward, also at the goal, as the authors' code does ("RewMod").

    Args:
        achieved_goal: ``[*B, 3]``.
        desired_goal: ``[*B, 3]``.
        collision: ``[*B, 1]`` (or ``[*B]``) bool, or a count of overlapping obstacles (nonzero = collision).

    Keyword Args:
        eta (float): the collision reward.
        distance_threshold (float): goal radius (strict ``<``). Defaults to 0.05.

    Returns:
        ``[*B, 1]`` rewards in the dtype of ``achieved_goal``.

    Examples:
        >>> ag = torch.zeros(3, 3)
        >>> dg = torch.tensor([[0.01, 0, 0], [0.2, 0, 0], [0.01, 0, 0]])
        >>> collision_penalty_reward(ag, dg, torch.tensor([[False], [False], [True]]), eta=-5.0)
        tensor([[ 0.],
                [-1.],
                [-5.]])
    """
    d = torch.linalg.vector_norm(achieved_goal - desired_goal, dim=-1, keepdim=True)
    r = torch.where(d < distance_threshold, 0.0, -1.0)
    if r.dtype != achieved_goal.dtype:
        r = r.to(achieved_goal.dtype)
    hit = collision if collision.dtype == torch.bool else collision != 0
    if hit.shape != r.shape:
        hit = hit.reshape(r.shape)
    return torch.where(hit, eta, r)


class CollisionPenaltyReward(Transform):
    """Replaces ``reward`` with eq. 14: ``eta`` on a collision, else 0 at the goal, else -1.

    A step collides when the puck box touches or overlaps any obstacle box (``d_i <= 0``). The flag is the
    env's ``collision`` (docs/design.md: 2-D box overlap, touching counts); where a tensordict has no such key, it is
    computed from ``object_box`` and ``obstacle_boxes`` (:func:`bbhgg.geometry.boxes_overlap`), so the
    reward also works on boxes from the perception. The collision reward **replaces** the goal reward, also
    at the goal (so ``r in {0, -1, eta}``), as the authors' code does; the paper's eq. 14 lists the cases
    in that order too.

    The goal test is ``||achieved_goal - desired_goal|| < distance_threshold``, recomputed from the goals
    (not read from the env's reward), so it also holds after a goal transform such as HGG's at reset.

    Use :meth:`reward_fn` as the HER ``reward_fn``: it reads ``("next", "achieved_goal")``,
    ``("next", "desired_goal")`` and ``("next", "collision")`` of a (relabelled) transition. Relabelling
    changes only the goals, so a stored collision keeps its ``eta``. As a replay-buffer transform,
    ``forward`` writes ``("next", "reward")`` the same way (but TorchRL's HER buffer runs its transform
    *before* relabelling: pass :meth:`reward_fn` to the buffer instead).

    Like TorchRL's reward transforms (``RewardScaling``, ``BinarizeReward``), ``in_keys`` are the reward entries
    it replaces and ``out_keys`` where the new rewards go (the same by default); the entries it reads to compute
    them are keyword arguments.

    Args:
        eta (float): the collision reward, ``<= -1`` (``-1`` makes a collision cost as much as a step away
            from the goal, i.e. the plain reward except at the goal).

    Keyword Args:
        in_keys (list of NestedKey): the reward entries replaced. Defaults to ``["reward"]``.
        out_keys (list of NestedKey): where the rewards are written, one per in-key. Defaults to ``in_keys``.
        distance_threshold (float): goal radius in metres. Defaults to 0.05 (paper Appendix A-B, delta_g).
        achieved_goal_key (NestedKey): Defaults to ``"achieved_goal"``.
        desired_goal_key (NestedKey): Defaults to ``"desired_goal"``.
        collision_key (NestedKey): Defaults to ``"collision"``.
        object_box_key (NestedKey): the puck box, for the fallback collision test. Defaults to ``"object_box"``.
        obstacle_boxes_key (NestedKey): the obstacle boxes, for the fallback. Defaults to ``"obstacle_boxes"``.

    Raises:
        ValueError: ``eta > -1`` or not finite; a non-positive ``distance_threshold``; in- and out-keys of
            different lengths.

    Examples:
        >>> from tensordict import TensorDict
        >>> t = CollisionPenaltyReward(eta=-3.0)
        >>> td = TensorDict({"next": {
        ...     "achieved_goal": torch.zeros(3, 3),
        ...     "desired_goal": torch.tensor([[0.0, 0, 0], [0.3, 0, 0], [0.0, 0, 0]]),
        ...     "collision": torch.tensor([[False], [False], [True]])}}, [3])
        >>> t.reward_fn(td)   # at the goal, away, collision at the goal
        tensor([[ 0.],
                [-1.],
                [-3.]])
        >>> from torchrl.envs import TransformedEnv
        >>> from bbhgg.envs import make_env
        >>> env = TransformedEnv(make_env("FetchMovingObstacle", 2, seed=0), CollisionPenaltyReward(eta=-3.0))
        >>> env.rand_step(env.reset())["next", "reward"].shape
        torch.Size([2, 1])
    """

    def __init__(self, eta: float, *, in_keys: Sequence[NestedKey] | None = None,
                 out_keys: Sequence[NestedKey] | None = None, distance_threshold: float = 0.05,
                 achieved_goal_key: NestedKey = "achieved_goal", desired_goal_key: NestedKey = "desired_goal",
                 collision_key: NestedKey = "collision", object_box_key: NestedKey = "object_box",
                 obstacle_boxes_key: NestedKey = "obstacle_boxes") -> None:
        eta = float(eta)
        if not math.isfinite(eta) or eta > -1.0:
            raise ValueError(f"eta must be a finite penalty <= -1 (eq. 14 asks eta < -1), got {eta}")
        if not distance_threshold > 0:
            raise ValueError(f"distance_threshold must be positive, got {distance_threshold}")
        in_keys = ["reward"] if in_keys is None else list(in_keys)
        out_keys = list(in_keys) if out_keys is None else list(out_keys)
        if not in_keys or len(in_keys) != len(out_keys):
            raise ValueError(f"in_keys and out_keys must be reward keys of the same length, got {in_keys}, {out_keys}")
        super().__init__(in_keys=in_keys, out_keys=out_keys)
        self.eta = eta
        self.distance_threshold = float(distance_threshold)
        self.achieved_goal_key, self.desired_goal_key = achieved_goal_key, desired_goal_key
        self.collision_key = collision_key
        self.object_box_key, self.obstacle_boxes_key = object_box_key, obstacle_boxes_key

    def collision(self, td: TensorDictBase) -> torch.Tensor:
        """The ``[*B, 1]`` bool collision flag of one level of a tensordict: its flag, or the box overlap.

        Args:
            td: a tensordict level holding ``collision_key``, or the puck and obstacle boxes.
        """
        flag = td.get(self.collision_key, None)
        if flag is not None:
            return flag if flag.dtype == torch.bool else flag != 0
        puck, boxes = td[self.object_box_key], td[self.obstacle_boxes_key]
        return boxes_overlap(puck[..., None, :], boxes).any(dim=-1, keepdim=True)

    def _reward(self, td: TensorDictBase) -> torch.Tensor:
        return collision_penalty_reward(td[self.achieved_goal_key], td[self.desired_goal_key], self.collision(td),
                                        eta=self.eta, distance_threshold=self.distance_threshold)

    def reward_fn(self, td: TensorDictBase) -> torch.Tensor:
        """The HER ``reward_fn``: eq. 14 of a transition's ``"next"`` step, ``[*B, 1]``.

        Args:
            td: transitions with ``("next", achieved_goal_key)``, ``("next", desired_goal_key)`` and
                ``("next", collision_key)`` (or the ``"next"`` boxes).

        Examples:
            >>> from bbhgg.replay import HindsightReplayBuffer
            >>> rb = HindsightReplayBuffer(CollisionPenaltyReward(eta=-5.0).reward_fn, horizon=100)
        """
        return self._reward(td["next"])

    def _write(self, td: TensorDictBase) -> TensorDictBase:
        reward = self._reward(td)
        for in_key, out_key in zip(self.in_keys, self.out_keys):
            old = td.get(in_key, None)
            td.set(out_key, reward if old is None or old.shape == reward.shape else reward.reshape(old.shape))
        return td

    def _call(self, next_tensordict: TensorDictBase) -> TensorDictBase:
        return self._write(next_tensordict)

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        """Transitions (a replay buffer's, a rollout's): the rewards of their ``"next"`` step."""
        self._write(tensordict.get("next"))
        return tensordict

    def transform_reward_spec(self, reward_spec: TensorSpec) -> TensorSpec:
        if isinstance(reward_spec, Composite):
            for in_key, out_key in zip(self.in_keys, self.out_keys):
                if in_key in reward_spec.keys(True):
                    old = reward_spec[in_key]
                    reward_spec[out_key] = Unbounded(old.shape, dtype=_float(old.dtype), device=old.device)
            return reward_spec
        return Unbounded(reward_spec.shape, dtype=_float(reward_spec.dtype), device=reward_spec.device)

    def __repr__(self) -> str:
        return (f"{type(self).__name__}(eta={self.eta}, distance_threshold={self.distance_threshold}, "
                f"in_keys={self.in_keys}, out_keys={self.out_keys})")


def _float(dtype: torch.dtype) -> torch.dtype:
    return dtype if dtype.is_floating_point else torch.float32
