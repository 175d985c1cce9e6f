"""Index inference (Algorithm 1) on synthetic slot trajectories, and on env rollouts; encoder obstacle regions."""
from __future__ import annotations

import numpy as np
import pytest
import torch

from bbhgg.perception import BboxEncoder, BboxEncoderConfig
from bbhgg.pipeline.index_inference import encoder_obstacle_regions, group_slots, infer_indices, slot_rollouts


def synthetic(rng, k=5, frames=51, episodes=10, puck=3, obstacles=(0, 4), empty_presence=0.1):
    """Slot trajectories: obstacles oscillate identically in A and B, the puck is pushed in B only."""
    t = np.arange(frames) / frames
    a = np.zeros((episodes, frames, k, 2))
    pres = np.full((episodes, frames, k), empty_presence)
    for j, s in enumerate(obstacles):
        phase = rng.uniform(0, 2 * np.pi, (episodes, 1))
        a[:, :, s, 0] = 0.4 * np.sin(2 * np.pi * 3 * t + phase) + 0.2 * j
        a[:, :, s, 1] = -0.5 + 0.5 * j
        pres[:, :, s] = rng.uniform(0.95, 1.0, (episodes, frames))
    a[:, :, puck] = rng.uniform(-0.5, 0.5, (episodes, 1, 2))
    pres[:, :, puck] = rng.uniform(0.9, 1.0, (episodes, frames))
    b = a + rng.normal(0, 0.003, a.shape)                     # encoder noise
    push = np.cumsum(rng.normal(0, 0.02, (episodes, frames, 2)), axis=1) + np.linspace(0, 0.2, frames)[None, :, None]
    b[:, :, puck] += push
    return a, pres, b


@pytest.mark.parametrize("seed", range(5))
@pytest.mark.parametrize("puck,obstacles", [(3, (0, 4)), (0, (1,)), (4, (0, 1, 2, 3)), (2, ())])
def test_picks_the_puck_and_the_obstacles(seed, puck, obstacles):
    a, pres, b = synthetic(np.random.default_rng(seed), puck=puck, obstacles=obstacles)
    r = infer_indices(a, pres, b)
    assert r.object_slot == puck
    assert r.obstacle_slots == sorted(obstacles)
    assert r.active_slots == sorted((puck, *obstacles))


def test_presence_threshold_is_strict_and_configurable():
    a, pres, b = synthetic(np.random.default_rng(0), puck=1, obstacles=(2,))
    pres[..., 2] = 0.79                                       # just below the threshold: not present
    r = infer_indices(a, pres, b)
    assert r.obstacle_slots == [] and r.object_slot == 1
    pres[..., 2] = 0.81
    assert infer_indices(a, pres, b).obstacle_slots == [2]
    pres[..., 2] = 0.75
    assert infer_indices(a, pres, b, threshold=0.7).obstacle_slots == [2]   # the authors' code used 0.7


def test_empty_or_malformed_input():
    a, pres, b = synthetic(np.random.default_rng(0))
    with pytest.raises(ValueError, match="no slot is present"):
        infer_indices(a, np.zeros_like(pres), b)
    with pytest.raises(ValueError, match="expected"):
        infer_indices(a, pres[..., :3], b)
    with pytest.raises(ValueError, match="expected"):
        infer_indices(a, pres, b[..., :3, :])


def test_rollouts_and_regions_through_an_encoder():
    torch.manual_seed(0)
    enc = BboxEncoder(BboxEncoderConfig(channels=(8, 8, 8), hidden=16))
    a = slot_rollouts("FetchMovingObstacle", enc, episodes=2, steps=4, random_actions=False, seed=3,
                      keys=("obstacle_boxes",))
    assert a["slot_boxes"].shape == (2, 5, 5, 4) and a["slot_presence"].shape == (2, 5, 5)
    assert a["obstacle_boxes"].shape == (2, 5, 1, 4)
    b = slot_rollouts("FetchMovingObstacle", enc, episodes=2, steps=4, random_actions=True, seed=3,
                      keys=("obstacle_boxes",))
    # the same seed: the obstacles follow the same trajectories whatever the actions
    assert torch.allclose(a["obstacle_boxes"], b["obstacle_boxes"])
    regions = encoder_obstacle_regions("FetchMovingObstacle", enc, {"object_slot": 0, "obstacle_slots": [2, 3]},
                                       episodes=2, steps=3)
    assert regions.boxes.shape == (2, 4) and regions.present.shape == (2,)
    ok = regions.present
    assert torch.isfinite(regions.boxes[ok]).all() and torch.isnan(regions.boxes[~ok]).all()


def test_a_puck_seen_in_two_slots_is_one_object():
    """MONet can give one object two slots; grouping keeps the duplicate out of the obstacles."""
    a, pres, b = synthetic(np.random.default_rng(1), puck=3, obstacles=(0, 1))
    a[..., 4, :], b[..., 4, :] = a[..., 3, :] + 0.01, b[..., 3, :] + 0.01       # slot 4: the puck again
    pres[..., 4] = 0.99
    half = np.full((*a.shape[:-1], 2), 0.05)
    boxes = np.concatenate([np.concatenate([a, half], -1), np.concatenate([b, half], -1)])
    plain = infer_indices(a, pres, b)
    assert plain.obstacle_slots == [0, 1, 4 if plain.object_slot == 3 else 3]     # Algorithm 1 alone: a fake obstacle
    r = infer_indices(a, pres, b, boxes=boxes)
    assert sorted(r.object_slots) == [3, 4] and r.object_slot in (3, 4)
    assert r.obstacle_groups == [[0], [1]] and r.obstacle_slots == [0, 1]


def test_group_slots_needs_coinciding_boxes_in_almost_every_frame():
    b = np.zeros((100, 3, 4))
    b[..., 2:] = 0.05
    b[:, 1, 0] = 0.5                               # apart ...
    b[:90, 1, 0] = 0.01                            # ... coinciding (IoU 0.82) in 90 % of the frames only
    b[:, 2, 0] = -0.1                              # always touching slot 0, never overlapping: another object
    assert group_slots(b, [0, 1, 2]) == [[0], [1], [2]]
    assert group_slots(b, [0, 1, 2], same_object_fraction=0.9) == [[0, 1], [2]]
