"""Energy-based prioritisation of episodes (Zhao & Tresp 2018), as the HGG code uses it (docs/design.md, "Learner")."""
from __future__ import annotations

from pathlib import Path

import torch
from safetensors.torch import load_file, save_file
from torchrl.data.replay_buffers.samplers import Sampler

__all__ = ["trajectory_energy", "EnergySampler"]


def trajectory_energy(achieved: torch.Tensor, *, delta_t: float = 0.04, g: float = 9.81,
                      clip_energy: float = 0.5) -> torch.Tensor:
    """Energy of each object trajectory.

    ``E_t = g (z_t - z_0) + 0.5 ||(p_t - p_{t-1}) / delta_t||^2`` for ``t = 1..T``; the per-transition energy is
    ``clip(E_t - E_{t-1}, 0, clip_energy)`` (the first one is ``clip(E_1, 0, clip_energy)``), summed over the
    trajectory. An object that never moves has energy 0.

    Args:
        achieved: ``[..., T + 1, 3]`` achieved goals (object positions) ``ag_0..ag_T``.

    Keyword Args:
        delta_t (float): the time step of the velocity term. Defaults to 0.04 (the original's constant).
        g (float): gravity. Defaults to 9.81.
        clip_energy (float): per-transition clip. Defaults to 0.5.

    Returns:
        ``[...]`` trajectory energies.

    Examples:
        >>> ag = torch.zeros(2, 6, 3)
        >>> ag[1, 3:, 0] = 0.01  # the second object moves 1 cm at t = 3
        >>> trajectory_energy(ag)
        tensor([0.0000, 0.0312])
    """
    potential = g * (achieved[..., 1:, 2] - achieved[..., :1, 2])
    velocity = (achieved[..., 1:, :] - achieved[..., :-1, :]) / delta_t
    total = potential + 0.5 * velocity.pow(2).sum(-1)
    transition = torch.cat([total[..., :1], total[..., 1:] - total[..., :-1]], dim=-1)
    return transition.clamp(0.0, clip_energy).sum(-1)


class EnergySampler(Sampler):
    """Samples transitions with probability proportional to their episode's energy.

    The storage holds whole episodes of a fixed length ``horizon``, episode ``e`` in rows
    ``e * horizon .. (e + 1) * horizon - 1``. An episode is drawn with probability proportional to its energy
    (plus ``eps``, so zero-energy episodes, in which the puck never moved, stay drawable but almost never are),
    then a step uniformly within it; no importance weights, as in the original. With ``uniform > 0`` an episode
    is drawn from the mixture ``(1 - uniform) * energy share + uniform / n_episodes``: a policy that stops moving
    the puck then still has its own episodes learned from (with ``uniform = 0``, the original, its episodes have
    almost no weight, so the critic's values of its actions are never corrected). (TorchRL's
    ``PrioritizedSampler`` would do this with per-transition priorities, but its C++ segment trees do not load
    with torch 2.13, so this is a small pure-torch sampler.)

    Args:
        horizon (int): the episode length T.
        capacity_episodes (int): episodes the storage holds.

    Keyword Args:
        eps (float): added to every energy. Defaults to 1e-6.
        uniform (float): share of the uniform distribution over the stored episodes in the mixture, in [0, 1].
            Defaults to 0 (the original: energy only).

    Examples:
        >>> s = EnergySampler(horizon=5, capacity_episodes=4)
        >>> s.update_priority(torch.arange(10), torch.tensor([0.0] * 5 + [1.0] * 5))
        >>> s.episode_energy[:2]
        tensor([0., 1.], dtype=torch.float64)
    """

    def __init__(self, horizon: int, capacity_episodes: int, *, eps: float = 1e-6, uniform: float = 0.0) -> None:
        if not 0.0 <= uniform <= 1.0:
            raise ValueError(f"uniform must be in [0, 1], got {uniform}")
        self.horizon = int(horizon)
        self.capacity_episodes = int(capacity_episodes)
        self.eps = float(eps)
        self.uniform = float(uniform)
        self.episode_energy = torch.zeros(self.capacity_episodes, dtype=torch.float64)

    def update_priority(self, index: torch.Tensor, priority: torch.Tensor, **kwargs) -> None:
        """Set the energy of the episodes holding ``index`` (one value per index, equal within an episode)."""
        index = torch.as_tensor(index).reshape(-1).long()
        priority = torch.as_tensor(priority, dtype=torch.float64).reshape(-1).expand(index.shape)
        self.episode_energy[index // self.horizon] = priority

    def weights(self, n_episodes: int) -> torch.Tensor:
        """The draw weights of the first ``n_episodes`` stored episodes (proportional to their probabilities)."""
        p = self.episode_energy[:n_episodes] + self.eps
        if self.uniform > 0:
            p = (1.0 - self.uniform) * p / p.sum() + self.uniform / n_episodes
        return p

    def sampling_ratio(self, episodes: torch.Tensor, n_episodes: int) -> float:
        """How often the stored episodes ``episodes`` are drawn, relative to their share of the buffer.

        ``(sum of their draw probabilities) / (len(episodes) / n_episodes)``: 1 where they are drawn as often as
        under uniform sampling, near 0 where the energy starves them (a policy that has stopped moving the puck:
        its own episodes are then hardly learned from). Logged per cycle for the cycle's new episodes as
        ``train/energy_newest_ratio``.

        Args:
            episodes: slots of stored episodes (each below ``n_episodes``).
            n_episodes (int): the number of stored episodes.

        Examples:
            >>> s = EnergySampler(horizon=1, capacity_episodes=4)
            >>> s.update_priority(torch.arange(4), torch.tensor([1.0, 1.0, 1.0, 0.0]))
            >>> round(s.sampling_ratio(torch.tensor([3]), 4), 4)    # a puck that never moved: almost never drawn
            0.0
            >>> round(s.sampling_ratio(torch.tensor([0, 1]), 4), 4)
            1.3333
        """
        episodes = torch.as_tensor(episodes).reshape(-1).long().unique()
        if len(episodes) == 0:
            raise ValueError("no episodes given")
        p = self.weights(n_episodes)
        return float(p[episodes].sum() / p.sum() * n_episodes / len(episodes))

    def sample(self, storage, batch_size: int) -> tuple[torch.Tensor, dict]:
        n_ep = len(storage) // self.horizon
        if n_ep == 0:
            raise RuntimeError("cannot sample from an empty buffer")
        ep = torch.multinomial(self.weights(n_ep), batch_size, replacement=True)
        t = torch.randint(self.horizon, (batch_size,))
        return ep * self.horizon + t, {}

    def _empty(self) -> None:
        self.episode_energy.zero_()

    def state_dict(self) -> dict:
        return {"episode_energy": self.episode_energy.clone()}

    def load_state_dict(self, state_dict: dict) -> None:
        energy = torch.as_tensor(state_dict["episode_energy"])
        if energy.shape != self.episode_energy.shape:
            raise ValueError(f"episode energies of shape {tuple(energy.shape)}, this sampler has "
                             f"{tuple(self.episode_energy.shape)}")
        self.episode_energy.copy_(energy)

    def dumps(self, path) -> None:
        """TorchRL's ``ReplayBuffer.dumps`` hook: the energies as ``energy_sampler.safetensors`` (no pickle)."""
        path = Path(path)
        path.mkdir(parents=True, exist_ok=True)
        save_file({"episode_energy": self.episode_energy.clone()}, str(path / "energy_sampler.safetensors"))

    def loads(self, path) -> None:
        """TorchRL's loading hook, reading what :meth:`dumps` wrote (safetensors, never a pickle)."""
        self.load_state_dict(load_file(str(Path(path) / "energy_sampler.safetensors"), device="cpu"))
