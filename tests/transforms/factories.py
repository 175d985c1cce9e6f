"""Picklable builders of each transform under test (a ParallelEnv worker process calls them)."""
from __future__ import annotations

import torch
from tensordict import TensorDict

from bbhgg.hgg import HGGSampler, TrajectoryPool
from bbhgg.perception import BboxEncoder, BboxEncoderConfig
from bbhgg.transforms import (BboxEncoderTransform, CollisionPenaltyReward, HGGGoalTransform, ObstacleStateExtension,
                              SlotsToBoxes)

from pointenv import CAMERA, PointPusherEnv

SMALL = BboxEncoderConfig(channels=(8, 8, 8), hidden=16)


def state_extension() -> ObstacleStateExtension:
    return ObstacleStateExtension(dt=PointPusherEnv.control_dt)


def collision_reward() -> CollisionPenaltyReward:
    return CollisionPenaltyReward(-3.0, in_keys=["reward"], out_keys=["reward"])


def bbox_encoder() -> BboxEncoderTransform:
    torch.manual_seed(0)                     # the same small random encoder in every process
    return BboxEncoderTransform(BboxEncoder(SMALL))


def slots_to_boxes() -> SlotsToBoxes:
    return SlotsToBoxes(4, [0], camera=CAMERA)


def zero_value(td) -> torch.Tensor:
    return torch.zeros(td.shape[0])


def hgg_pool(n: int = 8, steps: int = 5) -> TrajectoryPool:
    """Straight pushes from the table's centre in ``n`` directions, 0.25 m long."""
    angle = torch.arange(n) * (2 * torch.pi / n)
    t = torch.linspace(0, 0.25, steps)
    ag = torch.zeros(n, steps, 3)
    ag[..., 0], ag[..., 1] = torch.cos(angle)[:, None] * t, torch.sin(angle)[:, None] * t
    pool = TrajectoryPool(16)
    pool.extend(ag, TensorDict({"observation": torch.zeros(n, 4)}, [n]))
    return pool


def hgg_goals() -> HGGGoalTransform:
    sampler = HGGSampler(hgg_pool(), zero_value, noise=0.02, generator=torch.Generator().manual_seed(0))
    return HGGGoalTransform(sampler)
