"""Every transform of bbhgg/transforms through the shared test base, on a third-party env (and on bbhgg's own)."""
from __future__ import annotations

import functools
import math

import numpy as np
import pytest
import torch
from torchrl.data import Composite
from torchrl.envs import SerialEnv, TransformedEnv
from torchrl.envs.utils import check_env_specs, step_mdp

import bbhgg.transforms
from bbhgg.transforms import (AssignedStartGoal, AssignmentTable, BboxEncoderTransform, CollisionPenaltyReward,
                              HGGGoalTransform, ObstacleStateExtension, SlotsToBoxes)
from bbhgg.transforms.goal import GoalProtocolError
from bbhgg.transforms.reward import collision_penalty_reward

import factories
from pointenv import PointPusherEnv
from transform_base import TransformBase

ROWS = 12
# goals only (NaN starts), for the arrangements where the base env is a batched env that passes no reset input on
TABLE = AssignmentTable(ROWS)
TABLE.write(np.full((ROWS, 2), np.nan), np.c_[np.linspace(-0.2, 0.2, ROWS), np.full(ROWS, 0.15), np.zeros(ROWS)])


def teardown_module():
    TABLE.close()


class TestObstacleStateExtension(TransformBase):
    factory = staticmethod(factories.state_extension)
    out_keys = ["obstacle_features"]

    def check_values(self, td):
        assert td["obstacle_features"].shape[-1] == 11
        assert torch.isfinite(td["obstacle_features"]).all()


class TestCollisionPenaltyReward(TransformBase):
    factory = staticmethod(factories.collision_reward)
    out_keys = ["reward"]
    reset_out_keys = []

    def check_values(self, td):
        expect = collision_penalty_reward(td["achieved_goal"], td["desired_goal"], td["collision"], eta=-3.0)
        assert torch.equal(td["reward"], expect)


class TestBboxEncoderTransform(TransformBase):
    factory = staticmethod(factories.bbox_encoder)
    from_pixels = True
    out_keys = ["slot_boxes", "slot_presence"]

    def check_values(self, td):
        assert td["slot_boxes"].shape[-2:] == (5, 4) and ((td["slot_presence"] >= 0) & (td["slot_presence"] <= 1)).all()


class TestSlotsToBoxes(TransformBase):
    factory = staticmethod(factories.slots_to_boxes)
    upstream_factories = (factories.bbox_encoder,)
    from_pixels = True
    out_keys = ["object_box", "obstacle_boxes", "collision"]


class TestHGGGoalTransform(TransformBase):
    factory = staticmethod(factories.hgg_goals)
    out_keys = ["desired_goal"]
    goal_transform = True

    def check_values(self, td):
        # every goal is a pool point plus at most a few noise std on x, y
        pts = factories.hgg_pool().achieved.reshape(-1, 3)
        d = torch.cdist(td["desired_goal"].reshape(-1, 3)[:, :2], pts[:, :2]).min(-1).values
        assert (d < 0.15).all()


class TestAssignedStartGoal(TransformBase):
    factory = staticmethod(functools.partial(AssignedStartGoal, TABLE.path, ROWS))
    out_keys = ["desired_goal"]
    writes_offline = False              # a reset-only transform: a tensordict passes through

    def check_values(self, td):
        goals = torch.as_tensor(AssignmentTable.read(TABLE.path, ROWS, np.arange(ROWS))[:, 3:6], dtype=torch.float32)
        flat = td["desired_goal"].reshape(-1, 3)
        assert torch.equal(flat, goals[:flat.shape[0]])


def test_every_transform_is_covered():
    tested = {TestObstacleStateExtension: ObstacleStateExtension, TestCollisionPenaltyReward: CollisionPenaltyReward,
              TestBboxEncoderTransform: BboxEncoderTransform, TestSlotsToBoxes: SlotsToBoxes,
              TestHGGGoalTransform: HGGGoalTransform, TestAssignedStartGoal: AssignedStartGoal}
    exported = {getattr(bbhgg.transforms, n) for n in bbhgg.transforms.__all__}
    transforms = {c for c in exported if isinstance(c, type) and issubclass(c, torch.nn.Module)}
    assert transforms == set(tested.values())
    for test, cls in tested.items():
        assert isinstance(test().make_transform(), cls)


# ------------------------------------------------------------------------------------------- the goal protocol
class NoGoalEnv(PointPusherEnv):
    """A third-party env that does not take goals: no desired_goal in its state spec."""

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self.state_spec = Composite(shape=self.batch_size)


@pytest.mark.parametrize("factory", [factories.hgg_goals, functools.partial(AssignedStartGoal, TABLE.path, ROWS)])
def test_an_env_that_cannot_take_goals_says_so(factory):
    env = TransformedEnv(NoGoalEnv((2,)), factory())
    with pytest.raises(GoalProtocolError, match="does not take goals.*full_state_spec"):
        env.reset()


@pytest.mark.parametrize("shape", [(), (3,), (2, 3)])
def test_hgg_goals_for_any_batch_shape(shape):
    env = TransformedEnv(PointPusherEnv(shape), factories.hgg_goals())
    td = env.reset()
    n = math.prod(shape)
    t = env.transform
    assert t.last_goals.shape == (n, 3) and t.last_targets.shape == (n, 3)
    assert torch.equal(td["desired_goal"].reshape(n, 3), t.last_goals)
    td = env.rand_step(td)
    d = (td["next", "achieved_goal"] - td["desired_goal"]).norm(dim=-1, keepdim=True)
    assert torch.equal(td["next", "reward"], (d < 0.05).float() - 1)


def test_hgg_transform_matches_as_before_on_a_flat_batch():
    """The flattened matching of a [2, 3] batch is the matching of its 6 rows as a [6] batch."""
    env = TransformedEnv(PointPusherEnv((6,), seed=1), factories.hgg_goals())
    env23 = TransformedEnv(PointPusherEnv((2, 3), seed=1), factories.hgg_goals())
    torch.testing.assert_close(env23.reset()["desired_goal"].reshape(6, 3), env.reset()["desired_goal"])


@pytest.mark.parametrize("which", ["point", "bbhgg"])
def test_assigned_starts_and_goals(which):
    from bbhgg.envs import make_env

    starts = np.array([[0.1, -0.1], [np.nan, np.nan], [-0.05, 0.2]]) if which == "point" else \
        np.array([[1.25, 0.90], [np.nan, np.nan], [1.35, 0.95]])
    goals = np.array([[0.1, 0.1, 0.0], [0.2, 0.2, 0.0], [0.0, 0.0, 0.0]])
    table = AssignmentTable(3)
    table.write(starts, goals)
    base = PointPusherEnv((3,)) if which == "point" else make_env("FetchMovingObstacle", 3, seed=0)
    own = (PointPusherEnv((3,)) if which == "point" else make_env("FetchMovingObstacle", 3, seed=0)).reset()
    env = TransformedEnv(base, AssignedStartGoal(table.path, 3))
    td = env.reset()
    torch.testing.assert_close(td["achieved_goal"][[0, 2], :2], torch.as_tensor(starts[[0, 2]], dtype=torch.float32))
    torch.testing.assert_close(td["achieved_goal"][1], own["achieved_goal"][1])   # a NaN start: the env's own draw
    torch.testing.assert_close(td["desired_goal"], torch.as_tensor(goals, dtype=torch.float32))
    # a partial reset of env 0 only: env 2 keeps everything
    cur = step_mdp(env.rand_step(td))
    cur["_reset"] = torch.tensor([[True], [False], [False]])
    before = cur.clone()
    out = env.reset(cur)
    assert torch.equal(out["achieved_goal"][1:], before["achieved_goal"][1:])
    assert torch.equal(out["desired_goal"], td["desired_goal"])
    table.close()


class NoStartEnv(PointPusherEnv):
    """Takes goals, but ignores ``object_start``."""

    def _reset(self, tensordict=None, **kwargs):
        return super()._reset(None if tensordict is None else tensordict.exclude("object_start"), **kwargs)


def test_assigned_starts_need_an_env_that_reads_them():
    table = AssignmentTable(4)
    table.write(np.zeros((4, 2)) + 0.1, np.zeros((4, 3)))
    with pytest.raises(GoalProtocolError, match="object_start"):
        TransformedEnv(NoStartEnv((4,)), AssignedStartGoal(table.path, 4)).reset()
    # a SerialEnv hands the reset input on to its envs
    env = TransformedEnv(SerialEnv(2, functools.partial(PointPusherEnv, (2,))), AssignedStartGoal(table.path, 4))
    torch.testing.assert_close(env.reset()["achieved_goal"][..., :2], torch.full((2, 2, 2), 0.1))
    env.close()
    table.close()


def test_assigned_reseed_uses_the_env_seed_and_no_global_torch_reseed():
    table = AssignmentTable(2)
    table.write(np.full((2, 2), np.nan), np.zeros((2, 3)), seed=5)
    torch.manual_seed(123)
    before = torch.get_rng_state()
    a = TransformedEnv(PointPusherEnv((2,), seed=1), AssignedStartGoal(table.path, 2)).reset()
    b = TransformedEnv(PointPusherEnv((2,), seed=2), AssignedStartGoal(table.path, 2)).reset()
    assert torch.equal(a["achieved_goal"], b["achieved_goal"])        # both reseeded from the batch seed
    assert torch.equal(torch.get_rng_state(), before)                   # torch's global generator untouched
    with pytest.raises(RuntimeError, match="worker process"):
        TransformedEnv(PointPusherEnv((2,)), AssignedStartGoal(table.path, 2, reseed_torch=True)).reset()
    table.close()


def test_collision_reward_keys():
    t = CollisionPenaltyReward(-3.0, in_keys=["reward"], out_keys=["penalised"])
    env = TransformedEnv(PointPusherEnv((2,)), t)
    check_env_specs(env, seed=0)
    td = env.rand_step(env.reset())
    assert "penalised" in env.full_reward_spec.keys() and td["next", "penalised"].shape == (2, 1)
    with pytest.raises(ValueError, match="same length"):
        CollisionPenaltyReward(-3.0, in_keys=["reward"], out_keys=["a", "b"])


def test_assignment_table_removes_its_own_file():
    import gc
    import os
    import subprocess
    import sys

    t = AssignmentTable(2)
    assert os.path.exists(t.path)
    t.close()
    t.close()                                                   # twice is fine
    assert not os.path.exists(t.path)
    t = AssignmentTable(2)                                      # never closed: garbage collection removes it
    path = t.path
    del t
    gc.collect()
    assert not os.path.exists(path)
    # a process that exits without closing it leaves no file; a forked child's exit does not remove the parent's
    code = ("import os, sys\nfrom bbhgg.transforms import AssignmentTable\nt = AssignmentTable(2)\nprint(t.path)\n"
            "pid = os.fork()\nif pid == 0:\n    sys.exit(0)\nos.waitpid(pid, 0)\n"
            "print(os.path.exists(t.path))\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.split()
    assert out[1] == "True" and not os.path.exists(out[0])
    given = AssignmentTable(2, path=path)                       # a caller's file is the caller's
    given.close()
    assert os.path.exists(path)
    os.remove(path)
