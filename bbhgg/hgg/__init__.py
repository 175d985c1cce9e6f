"""Hindsight goal generation (HGG, Ren et al. 2019; paper eq. 3-4): trajectory pool, matching sampler, reset transform."""
from bbhgg.hgg.pool import TrajectoryPool
from bbhgg.hgg.sampler import HGGSampler

__all__ = ["TrajectoryPool", "HGGSampler"]
