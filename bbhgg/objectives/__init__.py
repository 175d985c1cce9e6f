"""Losses: DDPG and TD3 with HER's target-Q clip and action L2 term, on TorchRL's DDPGLoss and TD3Loss."""
from bbhgg.objectives.ddpg import HERDDPGLoss
from bbhgg.objectives.td3 import HERTD3Loss, independent_critics

__all__ = ["HERDDPGLoss", "HERTD3Loss", "independent_critics"]
