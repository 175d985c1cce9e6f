"""HGG's matching (paper eq. 3-4): one exploration goal per target pair, by an exact bipartite assignment."""
from __future__ import annotations

from collections.abc import Callable

import numpy as np
import torch
from scipy.optimize import linear_sum_assignment
from tensordict import TensorDictBase
from torchrl.data import ReplayBuffer

from bbhgg._precision import fast_dtype
from bbhgg.hgg.pool import TrajectoryPool, pool_episodes

__all__ = ["HGGSampler", "euclidean_pairwise"]


def euclidean_pairwise(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """``[N, d] x [M, d] -> [N, M]`` Euclidean distances."""
    return torch.cdist(a.double(), b.double())


class HGGSampler:
    """Chooses HGG's exploration goals for ``K`` target pairs ``(ag0_j, g_j)`` from a replay buffer of episodes.

    For pool trajectory ``i`` (points ``ag_t^i``, initial inputs ``s_0^i``) and target ``j``::

        w_ij = c * ||ag_0^i - ag0_j|| + min_t ( d(ag_t^i, g_j) - value_weight * V(s_0^i || ag_t^i) )

    with ``V`` the current critic's ``Q(x, pi(x))`` clipped to the Q range, ``d`` a pluggable distance
    (Euclidean, or a graph distance for G-HGG and Bbox-HGG). The assignment that minimises ``sum_j w_{i(j) j}``
    over distinct pool entries is solved exactly (``scipy.optimize.linear_sum_assignment``); target ``j``'s goal
    is ``ag_{t*}^{i(j)}`` (``t*`` the argmin above) plus Gaussian noise on x and y.

    One batched ``value_fn`` call over all pool points and one batched distance look-up per cycle; no Python
    loop over pool entries.

    ``value_weight``: the paper writes ``V / L``; with sparse -1/0 rewards ``V`` lies in ``[-1/(1-gamma), 0]``
    (up to -50) while distances are in metres, so the authors' code scales it by ``(1 - gamma) * max_dis / L``
    (``max_dis`` the largest target-pair distance) to make the value term a bounded tie-breaker. That is the
    default here (:meth:`default_value_weight`); ``1 / L`` gives the literal formula.

    HGG stops for good (``active`` becomes False and targets are returned unchanged) once more than
    ``stop_threshold`` of a cycle's exploration goals land within ``distance_threshold`` of that cycle's
    target goals (:meth:`update_stop`). With fewer pool entries than targets the pool is repeated (as the
    original pads it); an empty pool returns the targets' own goals (the documented fallback, plus noise).

    Args:
        pool (TrajectoryPool or torchrl.data.ReplayBuffer): the candidate trajectories: a :class:`TrajectoryPool`
            (a TorchRL replay buffer of whole episodes, read oldest first), or any TorchRL ``ReplayBuffer`` or
            storage whose items are whole episodes with ``"achieved_goal"`` ``[T + 1, 3]`` and ``"init"``, the
            initial inputs without the goal (:func:`~bbhgg.hgg.pool.pool_episodes`).
        value_fn: ``TensorDict [B] -> V [B]``; the TensorDict holds the pool's initial inputs with
            ``"desired_goal"`` set to the candidate goals.

    Keyword Args:
        distance: ``pairwise(points [N, 3], goals [K, 3]) -> [N, K]``; defaults to Euclidean.
        c (float): weight of the initial-state term. Defaults to 3.
        value_weight (float): weight of ``V`` (see above). Defaults to 0.02 * 0.5 / 5 = 0.002.
        noise (float): std of the Gaussian noise on x, y of each goal. Defaults to 0.05.
        stop_threshold (float): Defaults to 0.3.
        distance_threshold (float): Defaults to 0.05.
        generator (torch.Generator, optional): for the noise.
        value_range (tuple, optional): ``(v_min, v_max)`` bounds of ``value_fn`` (the Q clip). With it, ``V`` is
            evaluated only at points within ``value_weight * (v_max - v_min)`` of their trajectory's closest
            point to some target: the others can never be the argmin, so the result is exact. Defaults to None
            (every point).
        value_bf16 (bool, optional): evaluate ``value_fn`` under bfloat16 autocast (about 2x faster on a CPU with
            native bf16, about 4x slower on one without; the value term is a small tie-breaker, bf16's ~0.4 %
            error moves it by under a millimetre). Defaults to None: bf16 only where the CPU computes it
            natively (:func:`bbhgg._precision.fast_dtype`), fp32 elsewhere.

    Examples:
        >>> from tensordict import TensorDict
        >>> pool = TrajectoryPool(10)
        >>> ag = torch.zeros(2, 3, 3)
        >>> ag[0, :, 0] = torch.tensor([0.0, 0.1, 0.2])   # moves along +x
        >>> ag[1, :, 1] = torch.tensor([0.0, 0.1, 0.2])   # moves along +y
        >>> _ = pool.extend(ag, TensorDict({"observation": torch.zeros(2, 1)}, [2]))
        >>> s = HGGSampler(pool, lambda td: torch.zeros(td.shape[0]), noise=0.0)
        >>> s.sample(torch.zeros(2, 3), torch.tensor([[0.0, 0.3, 0.0], [0.3, 0.0, 0.0]]))
        tensor([[0.0000, 0.2000, 0.0000],
                [0.2000, 0.0000, 0.0000]])
    """

    def __init__(self, pool: TrajectoryPool | ReplayBuffer, value_fn: Callable[[TensorDictBase], torch.Tensor], *,
                 distance: Callable | None = None, c: float = 3.0, value_weight: float = 0.002,
                 noise: float = 0.05, stop_threshold: float = 0.3, distance_threshold: float = 0.05,
                 generator: torch.Generator | None = None, value_range: tuple[float, float] | None = None,
                 value_bf16: bool | None = None) -> None:
        self.pool = pool
        self.value_fn = value_fn
        self.distance = distance
        self.c, self.value_weight, self.noise = float(c), float(value_weight), float(noise)
        self.stop_threshold, self.distance_threshold = float(stop_threshold), float(distance_threshold)
        self.generator = generator
        self.value_bf16 = fast_dtype() == torch.bfloat16 if value_bf16 is None else bool(value_bf16)
        self.value_range = None if value_range is None else (float(value_range[0]), float(value_range[1]))
        self.last_value_fraction = 1.0
        self.active = True
        self.last_cost: float | None = None
        self.last_matched = False  # whether the latest goals came from the pool (the stop rule needs that)

    @staticmethod
    def default_value_weight(max_dis: float, *, gamma: float = 0.98, lipschitz: float = 5.0) -> float:
        """The authors' scaling of ``V``: ``(1 - gamma) * max_dis / L``."""
        return (1.0 - gamma) * float(max_dis) / lipschitz

    def _pairwise(self, a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
        if self.distance is None:
            return euclidean_pairwise(a, b)
        return torch.as_tensor(self.distance.pairwise(a, b), dtype=torch.float64)

    @torch.no_grad()
    def match(self, init_achieved: torch.Tensor, desired: torch.Tensor) -> torch.Tensor:
        """The noise-free matched goals ``[K, 3]`` for targets ``(init_achieved [K, 3], desired [K, 3])``."""
        k = desired.shape[0]
        n = len(self.pool)
        if n == 0:
            return desired.clone()
        achieved, init = pool_episodes(self.pool)          # [n, T+1, 3], [n]
        if n < k:                                          # pad by repetition so every target gets an entry
            rep = -(-k // n)
            achieved, init = achieved.repeat(rep, 1, 1), init.repeat(rep)
            n = achieved.shape[0]
        steps = achieved.shape[1]
        # V(s_0^i || ag_t^i) for every pool point in one batched call
        # d(ag_t^i, g_j) for all points and targets in one look-up
        d = self._pairwise(achieved.reshape(-1, 3), desired.double()).reshape(n, steps, k)
        # V(s_0^i || ag_t^i) in one batched call, on the points that can still win: with V in [v_min, v_max],
        # a point farther than min_t d + value_weight * (v_max - v_min) from every target is never the argmin
        keep = torch.ones(n, steps, dtype=torch.bool)
        if self.value_range is not None:
            margin = self.value_weight * (self.value_range[1] - self.value_range[0])
            keep = (d <= d.min(dim=1, keepdim=True).values + margin).any(-1)
        value = torch.full((n, steps), float(self.value_range[0]) if self.value_range else 0.0, dtype=torch.float64)
        inputs = init[:, None].expand(n, steps)[keep]
        inputs.set("desired_goal", achieved[keep].to(torch.float32))
        with torch.autocast("cpu", dtype=torch.bfloat16, enabled=self.value_bf16):
            value[keep] = self.value_fn(inputs).double()
        self.last_value_fraction = float(keep.double().mean())
        b = d - self.value_weight * value[..., None]
        best, t_star = b.min(dim=1)                        # [n, k]
        d0 = euclidean_pairwise(achieved[:, 0], init_achieved.double())   # [n, k]
        cost = (self.c * d0 + best).T                      # [k, n]
        rows, cols = linear_sum_assignment(cost.numpy())
        self.last_cost = float(cost[rows, cols].sum())
        goals = torch.empty_like(desired)
        goals[torch.as_tensor(rows)] = achieved[torch.as_tensor(cols), t_star[torch.as_tensor(cols), torch.as_tensor(rows)]].to(desired.dtype)
        return goals

    def sample(self, init_achieved: torch.Tensor, desired: torch.Tensor) -> torch.Tensor:
        """Exploration goals ``[K, 3]``: matched goals plus noise on x, y; the targets' goals once stopped."""
        if not self.active:
            return desired.clone()
        self.last_matched = len(self.pool) > 0
        goals = self.match(init_achieved, desired)
        if self.noise > 0:
            goals[:, :2] += self.noise * torch.randn(goals[:, :2].shape, generator=self.generator, dtype=goals.dtype)
        return goals

    def update_stop(self, explore_goals: torch.Tensor, target_goals: torch.Tensor) -> bool:
        """Switch HGG off if more than ``stop_threshold`` of ``explore_goals`` are within ``distance_threshold``
        of some target goal. Only goals matched from a non-empty pool count (with an empty pool the goals are
        the targets themselves). Returns whether HGG is still active."""
        if self.active and self.last_matched and len(explore_goals):
            near = (torch.cdist(explore_goals.double(), target_goals.double()) <= self.distance_threshold).any(1)
            if float(near.double().mean()) > self.stop_threshold:
                self.active = False
        return self.active

    def state_dict(self) -> dict:
        """The pool, the stop state and the noise generator's state (a resumed run draws the same noise)."""
        state = {"pool": self.pool.state_dict(), "active": self.active}
        if self.generator is not None:
            state["generator"] = self.generator.get_state()
        return state

    def load_state_dict(self, state: dict) -> None:
        self.pool.load_state_dict(state["pool"])
        self.active = bool(state["active"])
        if self.generator is not None and "generator" in state:     # older checkpoints did not save it
            self.generator.set_state(state["generator"])
