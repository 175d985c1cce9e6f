"""Hindsight replay on TorchRL's buffers: HER with the wrap-around fix, energy-based episode prioritisation."""
from bbhgg.replay.energy import EnergySampler, trajectory_energy
from bbhgg.replay.her import HindsightReplayBuffer, goal_reward

__all__ = ["HindsightReplayBuffer", "EnergySampler", "trajectory_energy", "goal_reward"]
