"""The pool of recent achieved-goal trajectories that HGG picks its exploration goals from."""
from __future__ import annotations

import torch
from tensordict import TensorDict, TensorDictBase

__all__ = ["TrajectoryPool"]


class TrajectoryPool:
    """A ring buffer of the last ``capacity`` trajectories in which the object moved.

    Each entry is an achieved-goal trajectory ``ag_0..ag_T`` ``[T + 1, 3]`` plus the episode's initial policy
    inputs without the goal (e.g. ``observation`` and ``obstacle_features`` at ``t = 0``), which HGG's value
    term ``V(s_0 || ag_t)`` needs. A trajectory enters only if ``||ag_T - ag_0|| > min_motion``.

    Args:
        capacity (int): trajectories kept. Defaults to 1000.

    Keyword Args:
        min_motion (float): the movement filter, metres. Defaults to 0.01.

    Examples:
        >>> pool = TrajectoryPool(4)
        >>> ag = torch.zeros(3, 6, 3)
        >>> ag[1:, -1, 0] = 0.05          # episodes 1 and 2 moved the puck
        >>> pool.extend(ag, TensorDict({"observation": torch.randn(3, 25)}, [3]))
        2
        >>> len(pool), pool.achieved.shape
        (2, torch.Size([2, 6, 3]))
    """

    def __init__(self, capacity: int = 1000, *, min_motion: float = 0.01) -> None:
        if capacity <= 0:
            raise ValueError("capacity must be positive")
        self.capacity = int(capacity)
        self.min_motion = float(min_motion)
        self._achieved: torch.Tensor | None = None
        self._init: TensorDictBase | None = None
        self._count = 0  # trajectories ever inserted

    def __len__(self) -> int:
        return min(self._count, self.capacity)

    def extend(self, achieved: torch.Tensor, init: TensorDictBase) -> int:
        """Insert the moving ones of ``achieved`` ``[E, T + 1, 3]`` with their initial inputs ``init`` ``[E]``.

        Returns:
            how many were inserted.
        """
        moved = (achieved[:, -1] - achieved[:, 0]).norm(dim=-1) > self.min_motion
        achieved, init = achieved[moved], init[moved]
        n = achieved.shape[0]
        if n == 0:
            return 0
        if self._achieved is None:
            self._achieved = torch.zeros((self.capacity, *achieved.shape[1:]), dtype=achieved.dtype)
            self._init = init[:1].expand(self.capacity).clone().zero_()
        if n > self.capacity:
            achieved, init, n = achieved[-self.capacity:], init[-self.capacity:], self.capacity
        idx = (self._count + torch.arange(n)) % self.capacity
        self._achieved[idx] = achieved
        self._init[idx] = init
        self._count += n
        return n

    def _order(self) -> torch.Tensor:
        n = len(self)
        start = self._count % self.capacity if self._count > self.capacity else 0
        return (start + torch.arange(n)) % self.capacity

    @property
    def achieved(self) -> torch.Tensor:
        """``[len, T + 1, 3]``, oldest first."""
        if self._achieved is None:
            return torch.zeros(0, 0, 3)
        return self._achieved[self._order()]

    @property
    def init(self) -> TensorDictBase:
        """``[len]`` initial policy inputs (without the goal), oldest first."""
        if self._init is None:
            return TensorDict({}, [0])
        return self._init[self._order()]

    def state_dict(self) -> dict:
        return {"achieved": self._achieved, "init": None if self._init is None else self._init.to_dict(),
                "count": self._count, "capacity": self.capacity, "min_motion": self.min_motion}

    def load_state_dict(self, state: dict) -> None:
        if state["capacity"] != self.capacity:
            raise ValueError(f"pool capacity {state['capacity']} in the state, {self.capacity} here")
        self._achieved = state["achieved"]
        self._init = None if state["init"] is None else TensorDict(state["init"], [self.capacity])
        self._count = int(state["count"])
