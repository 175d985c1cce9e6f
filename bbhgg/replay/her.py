"""Hindsight replay on TorchRL's :class:`~torchrl.data.HERReplayBuffer`, fixed, and fed whole episodes."""
from __future__ import annotations

from collections.abc import Callable

import torch
from tensordict import TensorDictBase
from torchrl.data import HERReplayBuffer, LazyTensorStorage
from torchrl.data.replay_buffers.samplers import RandomSampler

from bbhgg.replay.energy import EnergySampler, trajectory_energy

__all__ = ["HindsightReplayBuffer", "goal_reward"]


def goal_reward(distance_threshold: float = 0.05) -> Callable[[TensorDictBase], torch.Tensor]:
    """The sparse goal reward ``0`` within ``distance_threshold`` of the goal, ``-1`` otherwise, as a HER ``reward_fn``.

    It reads ``("next", "achieved_goal")`` and ``("next", "desired_goal")`` of the (relabelled) transition.

    Examples:
        >>> from tensordict import TensorDict
        >>> td = TensorDict({"next": {"achieved_goal": torch.zeros(2, 3),
        ...                           "desired_goal": torch.tensor([[0.01, 0, 0], [0.1, 0, 0]])}}, [2])
        >>> goal_reward()(td)
        tensor([[ 0.],
                [-1.]])
    """

    def reward_fn(td: TensorDictBase) -> torch.Tensor:
        d = (td["next", "achieved_goal"] - td["next", "desired_goal"]).norm(dim=-1, keepdim=True)
        return (d < distance_threshold).to(torch.float32) - 1.0

    return reward_fn


class HindsightReplayBuffer(HERReplayBuffer):
    """HER replay ("future" on ``ag_{t+1..T}``) over whole episodes, with optional energy-based prioritisation.

    A thin subclass of TorchRL 0.14.1's :class:`~torchrl.data.HERReplayBuffer` that fixes what breaks there:

    * **wrap-around crash**: the parent keys its episode cache on a tuple holding the storage's cursor
      *tensor*, and comparing that tuple raises ``Boolean value of Tensor ... is ambiguous`` on the first
      sample after the storage wraps. Here the key is ``(len(storage), write count)``;
    * **interleaved episodes**: the parent finds episodes from done flags in storage order, so rows must be
      stored episode by episode. :meth:`extend_episodes` takes ``[n_episodes, T]`` batches (a collector's
      ``[n_envs, T]`` output), checks that each row is one whole episode, and writes them contiguously;
    * **speed**: the goal rows are read as one column (the parent fetches whole transitions for them);
    * **goal offset**: goals are drawn from ``("next", "achieved_goal")`` of a step ``t' in [t, T-1]``, i.e.
      from ``ag_{t+1..T}`` as in the original code (the parent's default key would also allow ``ag_t``).

    The reward of relabelled rows is recomputed by ``reward_fn`` on the whole transition, so a stored
    ``("next", "collision")`` flag survives relabelling. 80 % of each batch is relabelled (the parent relabels
    the first ``her_ratio`` share of the rows; the original drew a Bernoulli per row).

    Args:
        reward_fn: ``td -> reward [B, 1]`` for relabelled transitions, e.g. :func:`goal_reward`.

    Keyword Args:
        capacity_episodes (int): episodes kept (FIFO). Defaults to 10 000.
        horizon (int): the fixed episode length T.
        energy (bool): energy-based episode prioritisation (:class:`EnergySampler`). Defaults to True.
        energy_delta_t (float): the time step of the energy's velocity term. Defaults to 0.04.
        energy_uniform (float): share of uniform episode sampling mixed into the energy's
            (:class:`EnergySampler` ``uniform``). Defaults to 0 (the original).
        her_ratio (float): share of relabelled rows. Defaults to 0.8.
        batch_size (int): default sample size. Defaults to 256.
        device: storage device. Defaults to "cpu".
        recompute (str): whose reward ``reward_fn`` recomputes: ``"relabelled"`` rows only (TorchRL's
            behaviour; the others keep the stored reward) or ``"all"`` rows of a batch, so a change of the
            reward (e.g. a collision penalty switched on during training) reaches every sampled transition.
            Defaults to ``"relabelled"``.

    Examples:
        >>> from tensordict import TensorDict
        >>> T = 5
        >>> ep = TensorDict({
        ...     "observation": torch.randn(2, T, 4), "desired_goal": torch.zeros(2, T, 3),
        ...     "achieved_goal": torch.randn(2, T, 3), "action": torch.randn(2, T, 4),
        ...     "next": {"observation": torch.randn(2, T, 4), "desired_goal": torch.zeros(2, T, 3),
        ...              "achieved_goal": torch.randn(2, T, 3), "reward": -torch.ones(2, T, 1),
        ...              "done": torch.arange(T).eq(T - 1).expand(2, T)[..., None],
        ...              "truncated": torch.arange(T).eq(T - 1).expand(2, T)[..., None]}}, [2, T])
        >>> rb = HindsightReplayBuffer(goal_reward(), capacity_episodes=4, horizon=T, energy=False, batch_size=8)
        >>> rb.extend_episodes(ep).shape
        torch.Size([10])
        >>> rb.sample()["next", "reward"].shape
        torch.Size([8, 1])
    """

    def __init__(self, reward_fn: Callable[[TensorDictBase], torch.Tensor], *, horizon: int,
                 capacity_episodes: int = 10_000, energy: bool = True, energy_delta_t: float = 0.04,
                 energy_uniform: float = 0.0, her_ratio: float = 0.8, batch_size: int = 256,
                 device: str | torch.device = "cpu", recompute: str = "relabelled") -> None:
        if horizon <= 0 or capacity_episodes <= 0:
            raise ValueError("horizon and capacity_episodes must be positive")
        if energy_uniform and not energy:
            raise ValueError("energy_uniform mixes into the energy sampling: it needs energy=True")
        if recompute not in ("relabelled", "all"):
            raise ValueError(f"recompute must be 'relabelled' or 'all', got {recompute!r}")
        self.recompute = recompute
        capacity = capacity_episodes * horizon
        sampler = EnergySampler(horizon, capacity_episodes, uniform=energy_uniform) if energy else RandomSampler()
        super().__init__(reward_fn, her_ratio=her_ratio, strategy="future", goal_key="desired_goal",
                         achieved_goal_key=("next", "achieved_goal"), sampler=sampler,
                         storage=LazyTensorStorage(capacity, device=device), batch_size=batch_size)
        self.horizon = int(horizon)
        self.capacity_episodes = int(capacity_episodes)
        self.energy = bool(energy)
        self.energy_delta_t = float(energy_delta_t)

    # -- the fix of the wrap-around crash -------------------------------------------------------------------
    def _storage_cache_key(self, storage) -> tuple:
        return (len(storage), int(self.write_count))

    def _sample(self, batch_size: int):
        """The parent's relabelling, reading only the goal column for the goal rows (the parent fetches whole
        transitions for them)."""
        self._validate_storage_keys()
        data, info = super(HERReplayBuffer, self)._sample(batch_size)
        idx = info["index"]
        idx = torch.as_tensor(idx[0] if isinstance(idx, tuple) else idx)
        episode_ends = self._get_episode_ends(self._storage)
        n_her = int(idx.shape[0] * self.her_ratio)
        if len(episode_ends) == 0 or n_her == 0:
            if self.recompute == "all" and len(episode_ends):
                with data.unlock_():
                    data.set_(self.reward_key, self.reward_fn(data))
            return data, info
        storage_idx = idx[:n_her]
        ep_starts, ep_ends = self._get_episode_range(storage_idx, episode_ends)
        src = self._sample_goal_indices(storage_idx, ep_starts, ep_ends, len(self._storage))
        goals = self._storage._storage.get(self.achieved_goal_key)[src]
        her = data[:n_her]
        with data.unlock_():
            her.set_(self.goal_key, goals)
            if her.get(self._next_key(self.goal_key), None) is not None:
                her.set_(self._next_key(self.goal_key), goals)
            if self.recompute == "all":
                data.set_(self.reward_key, self.reward_fn(data))
            else:
                her.set_(self.reward_key, self.reward_fn(her))
        return data, info

    @property
    def n_episodes(self) -> int:
        return len(self) // self.horizon

    def extend_episodes(self, episodes: TensorDictBase) -> torch.Tensor:
        """Store ``[n_episodes, T]`` whole episodes; returns the storage indices written.

        Raises:
            ValueError: if the batch is not ``[n, T]``, or a row is not one whole episode (done only at its
                last step).
        """
        if episodes.batch_dims != 2 or episodes.shape[1] != self.horizon:
            raise ValueError(f"expected [n_episodes, {self.horizon}] episodes, got {tuple(episodes.shape)}")
        done = episodes["next", "done"].reshape(episodes.shape)
        if not bool(done[:, -1].all()) or bool(done[:, :-1].any()):
            raise ValueError("each row must be one whole episode: done at its last step and only there")
        index = self.extend(episodes.reshape(-1))
        if self.energy:
            ag = torch.cat([episodes["achieved_goal"][:, :1], episodes["next", "achieved_goal"]], dim=1)
            e = trajectory_energy(ag.double(), delta_t=self.energy_delta_t).to(torch.float32)
            self.update_priority(index, e.repeat_interleave(self.horizon))
        return index
