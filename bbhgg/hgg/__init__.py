"""Hindsight goal generation (HGG, Ren et al. 2019; SPEC §5): trajectory pool, matching sampler, reset transform."""
from bbhgg.hgg.pool import TrajectoryPool
from bbhgg.hgg.sampler import HGGSampler

__all__ = ["TrajectoryPool", "HGGSampler"]
