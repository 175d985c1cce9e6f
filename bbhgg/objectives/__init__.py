"""Losses: DDPG with HER's target-Q clip and action L2 term, on TorchRL's DDPGLoss."""
from bbhgg.objectives.ddpg import HERDDPGLoss

__all__ = ["HERDDPGLoss"]
