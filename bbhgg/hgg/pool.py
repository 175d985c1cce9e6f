"""The pool of recent achieved-goal trajectories that HGG picks its exploration goals from: a TorchRL replay buffer
of whole episodes."""
from __future__ import annotations

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.utils import NestedKey
from torchrl.data import LazyTensorStorage, ReplayBuffer

__all__ = ["TrajectoryPool", "pool_episodes"]


class TrajectoryPool:
    """The last ``capacity`` trajectories in which the object moved, in a TorchRL ``ReplayBuffer``.

    Each item of :attr:`buffer` (a ``ReplayBuffer`` over a ``LazyTensorStorage`` of ``capacity`` items, written
    round-robin: the newest replace the oldest) is one whole episode: ``"achieved_goal"`` ``[T + 1, 3]``, the
    achieved goals ``ag_0..ag_T``, and ``"init"``, the episode's initial policy inputs without the goal (e.g.
    ``observation`` and ``obstacle_features`` at ``t = 0``), which HGG's value term ``V(s_0 || ag_t)`` needs. A
    trajectory enters only if ``||ag_T - ag_0|| > min_motion``.

    Feed it the collector batches (or rollouts) that feed the DDPG buffer, with :meth:`extend_episodes`; or
    give :class:`~bbhgg.hgg.HGGSampler` any ``ReplayBuffer`` whose items have this layout
    (:func:`pool_episodes`).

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
        >>> pool.buffer.sample(1)["achieved_goal"].shape   # a TorchRL replay buffer of whole episodes
        torch.Size([1, 6, 3])
    """

    def __init__(self, capacity: int = 1000, *, min_motion: float = 0.01) -> None:
        if capacity <= 0:
            raise ValueError("capacity must be positive")
        self.capacity = int(capacity)
        self.min_motion = float(min_motion)
        self.buffer = ReplayBuffer(storage=LazyTensorStorage(self.capacity))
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
        if n > self.capacity:
            achieved, init, n = achieved[-self.capacity:], init[-self.capacity:], self.capacity
        self.buffer.extend(TensorDict({"achieved_goal": achieved, "init": init.clone()}, [n]))
        self._count += n
        return n

    def extend_episodes(self, episodes: TensorDictBase, init_keys: list[NestedKey],
                        achieved_goal_key: NestedKey = "achieved_goal") -> int:
        """Insert whole episodes in TorchRL's rollout layout ``[E, T]`` (a collector batch of whole episodes):
        ``ag_0`` from the root of step 0, ``ag_1..ag_T`` from ``"next"``, the initial inputs ``init_keys`` of step 0.

        Examples:
            >>> from bbhgg.envs import make_env
            >>> env = make_env("FetchPush", 2, seed=0)
            >>> pool = TrajectoryPool(10, min_motion=0.0)
            >>> pool.extend_episodes(env.rollout(5, break_when_any_done=False), ["observation"])
            2
            >>> pool.achieved.shape
            torch.Size([2, 6, 3])
        """
        nxt = ("next", achieved_goal_key) if isinstance(achieved_goal_key, str) else ("next", *achieved_goal_key)
        achieved = torch.cat([episodes[achieved_goal_key][:, :1], episodes[nxt]], dim=1)
        return self.extend(achieved, episodes[:, 0].select(*init_keys))

    def _order(self) -> torch.Tensor:
        n = len(self)
        start = self._count % self.capacity if self._count > self.capacity else 0
        return (start + torch.arange(n)) % self.capacity

    def episodes(self) -> TensorDictBase:
        """The ``[len]`` items, oldest first."""
        if len(self) == 0:
            return TensorDict({"achieved_goal": torch.zeros(0, 0, 3), "init": TensorDict({}, [0])}, [0])
        return self.buffer.storage[self._order()]

    @property
    def achieved(self) -> torch.Tensor:
        """``[len, T + 1, 3]``, oldest first."""
        return self.episodes()["achieved_goal"]

    @property
    def init(self) -> TensorDictBase:
        """``[len]`` initial policy inputs (without the goal), oldest first."""
        return self.episodes()["init"]

    def state_dict(self) -> dict:
        """Plain tensors and numbers (no pickled objects): the items oldest first, the insert count."""
        if len(self) == 0:
            return {"achieved": None, "init": None, "count": self._count, "capacity": self.capacity,
                    "min_motion": self.min_motion, "order": "oldest_first"}
        eps = self.episodes()
        return {"achieved": eps["achieved_goal"].clone(), "init": eps["init"].to_dict(), "count": self._count,
                "capacity": self.capacity, "min_motion": self.min_motion, "order": "oldest_first"}

    def load_state_dict(self, state: dict) -> None:
        """Restore :meth:`state_dict` (also the ring layout of earlier versions: ``capacity`` rows, no ``order``)."""
        if state["capacity"] != self.capacity:
            raise ValueError(f"pool capacity {state['capacity']} in the state, {self.capacity} here")
        count = int(state["count"])
        self.buffer.empty()
        self._count = 0
        if state["achieved"] is None or count == 0:
            self._count = count
            return
        achieved = state["achieved"]
        init = TensorDict(state["init"], [achieved.shape[0]])
        if state.get("order") != "oldest_first":      # the earlier ring layout: capacity rows, count inserted
            self._count = count
            order = self._order()
            achieved, init = achieved[order], init[order]
        n = achieved.shape[0]
        self.buffer.extend(TensorDict({"achieved_goal": achieved, "init": init}, [n]))
        self._count = n          # reloaded oldest first from slot 0: the ring's cursor is n (mod capacity)


def pool_episodes(source, *, achieved_goal_key: NestedKey = "achieved_goal",
                  init_key: NestedKey = "init") -> tuple[torch.Tensor, TensorDictBase]:
    """The candidate trajectories ``[n, T + 1, 3]`` and initial inputs ``[n]`` of a :class:`TrajectoryPool` (oldest
    first) or of any TorchRL ``ReplayBuffer`` / storage whose items are whole episodes with ``achieved_goal_key``
    ``[T + 1, 3]`` and ``init_key`` (a tensordict of the initial inputs without the goal), in storage order.

    Examples:
        >>> rb = ReplayBuffer(storage=LazyTensorStorage(8))
        >>> _ = rb.extend(TensorDict({"achieved_goal": torch.zeros(2, 4, 3),
        ...                           "init": {"observation": torch.zeros(2, 5)}}, [2]))
        >>> ag, init = pool_episodes(rb)
        >>> ag.shape, init.batch_size
        (torch.Size([2, 4, 3]), torch.Size([2]))
    """
    if isinstance(source, TrajectoryPool):
        eps = source.episodes()
    else:
        storage = getattr(source, "storage", source)
        n = len(storage)
        if n == 0:
            return torch.zeros(0, 0, 3), TensorDict({}, [0])
        eps = storage[torch.arange(n)]
    return eps[achieved_goal_key], eps[init_key]
