"""Collision reward (eq. 14): the three cases, the replacement at the goal, the box fallback, env and HER use."""
from __future__ import annotations

import numpy as np
import pytest
import torch
from tensordict import TensorDict
from torch import nn
from torchrl.data import LazyTensorStorage, ReplayBuffer, TensorDictReplayBuffer
from torchrl.envs import Compose, TransformedEnv
from torchrl.envs.utils import check_env_specs

from bbhgg.envs import make_env
from bbhgg.replay import HindsightReplayBuffer
from bbhgg.transforms import CollisionPenaltyReward, ObstacleStateExtension
from bbhgg.transforms.reward import collision_penalty_reward

ETA = -5.0


def next_step(batch: tuple[int, ...], goal_offset: torch.Tensor, collision: torch.Tensor) -> TensorDict:
    """Transitions whose next achieved goal is the origin and desired goal ``goal_offset`` [*batch, 3]."""
    return TensorDict({"next": {"achieved_goal": torch.zeros(*batch, 3), "desired_goal": goal_offset,
                                "collision": collision, "reward": torch.zeros(*batch, 1)}}, batch)


CASES = torch.tensor([[0.01, 0.0, 0.0], [0.0, 0.2, 0.0], [0.3, 0.0, 0.1], [0.0, 0.0, 0.02]])
HITS = torch.tensor([[False], [False], [True], [True]])
EXPECT = torch.tensor([[0.0], [-1.0], [ETA], [ETA]])   # goal, away, collision away, collision AT the goal


class TestCollisionPenaltyReward:
    def test_three_cases_and_collision_at_goal(self):
        t = CollisionPenaltyReward(ETA)
        assert torch.equal(t.reward_fn(next_step((4,), CASES, HITS)), EXPECT)
        assert torch.equal(collision_penalty_reward(torch.zeros(4, 3), CASES, HITS, eta=ETA), EXPECT)

    def test_threshold_is_strict(self):
        t = CollisionPenaltyReward(-3.0, distance_threshold=0.5)
        goals = torch.tensor([[0.5, 0.0, 0.0], [0.4999, 0.0, 0.0]])
        assert t.reward_fn(next_step((2,), goals, torch.zeros(2, 1, dtype=torch.bool))).ravel().tolist() == [-1.0, 0.0]

    def test_collision_count_counts_as_flag(self):
        """The original stored the number of overlapping obstacles; any nonzero count is a collision."""
        r = collision_penalty_reward(torch.zeros(3, 3), torch.zeros(3, 3), torch.tensor([[0], [2], [1]]), eta=-2.0)
        assert r.ravel().tolist() == [0.0, -2.0, -2.0]

    @pytest.mark.parametrize("eta", [-0.5, 0.0, 1.0, float("nan"), float("-inf")])
    def test_bad_eta_raises(self, eta):
        with pytest.raises(ValueError, match="eta"):
            CollisionPenaltyReward(eta)

    def test_eta_minus_one_is_allowed(self):
        assert CollisionPenaltyReward(-1.0).eta == -1.0

    def test_collision_from_boxes_when_flag_absent(self):
        puck = torch.tensor([[0.0, 0.0, 0.1, 0.1]]).expand(4, 4)
        obst = torch.tensor([
            [[0.3, 0.0, 0.2, 0.1], [5.0, 5.0, 0.1, 0.1]],     # touching along x: collision
            [[0.31, 0.0, 0.2, 0.1], [5.0, 5.0, 0.1, 0.1]],    # 1 cm apart: none
            [[5.0, 5.0, 0.1, 0.1], [0.0, 0.1, 0.1, 0.1]],     # the second obstacle overlaps
            [[0.5, 0.5, 0.2, 0.2], [-0.5, 0.5, 0.2, 0.2]],    # both clear (diagonal gaps)
        ])
        td = TensorDict({"next": {"achieved_goal": torch.zeros(4, 3), "desired_goal": torch.zeros(4, 3),
                                  "object_box": puck, "obstacle_boxes": obst}}, [4])
        assert CollisionPenaltyReward(ETA).reward_fn(td).ravel().tolist() == [ETA, 0.0, ETA, 0.0]
        no_obstacle = TensorDict({"next": {"achieved_goal": torch.zeros(2, 3), "desired_goal": torch.ones(2, 3),
                                           "object_box": torch.zeros(2, 4),
                                           "obstacle_boxes": torch.zeros(2, 0, 4)}}, [2])
        assert CollisionPenaltyReward(ETA).reward_fn(no_obstacle).ravel().tolist() == [-1.0, -1.0]

    @pytest.mark.parametrize("batch", [(), (4,), (6, 4)])
    def test_transform_no_env(self, batch):
        g = torch.Generator().manual_seed(0)
        goal = torch.rand(*batch, 3, generator=g) * 0.1
        hit = torch.rand(*batch, 1, generator=g) < 0.3
        out = CollisionPenaltyReward(ETA)(next_step(batch, goal, hit))
        expect = torch.where(hit, ETA, (goal.norm(dim=-1, keepdim=True) < 0.05).float() - 1)
        assert out["next", "reward"].shape == (*batch, 1)
        assert torch.equal(out["next", "reward"], expect)

    def test_transform_compose_and_model(self):
        td = next_step((4,), CASES, HITS)
        assert torch.equal(Compose(CollisionPenaltyReward(ETA))(td.clone())["next", "reward"], EXPECT)
        assert torch.equal(nn.Sequential(CollisionPenaltyReward(ETA))(td.clone())["next", "reward"], EXPECT)

    def test_transform_inverse(self):
        pytest.skip("no inverse: the transform only rewrites the reward")

    @pytest.mark.parametrize("rbtype", [ReplayBuffer, TensorDictReplayBuffer])
    def test_transform_rb(self, rbtype):
        rb = rbtype(storage=LazyTensorStorage(8), batch_size=4, transform=CollisionPenaltyReward(ETA))
        rb.extend(next_step((4,), CASES, HITS))
        s = rb[torch.arange(4)]
        assert torch.equal(s["next", "reward"], EXPECT)

    @pytest.mark.parametrize("task", ["FetchMovingObstacle", "FetchMovingCom", "FetchPush"])
    def test_single_trans_env_check(self, task):
        env = TransformedEnv(make_env(task, 2, seed=0), Compose(ObstacleStateExtension(), CollisionPenaltyReward(ETA)))
        check_env_specs(env)
        assert env.reward_spec.shape == (2, 1) and env.reward_spec.dtype == torch.float32

    def test_transform_env_gives_eta_on_collision(self):
        """A puck left in the bar's lane gets hit: those steps give eta, the others the env's own reward."""
        env = TransformedEnv(make_env("FetchMovingObstacle", 1, seed=0), CollisionPenaltyReward(ETA))
        td = env.reset()
        td = env.base_env.place(object_xy=np.array([[1.50, float(td["obstacle_boxes"][0, 0, 1])]]))
        rewards, hits, plain = [], [], []
        for _ in range(40):
            out = env.step(td.set("action", torch.zeros(1, 4)))["next"]
            rewards.append(out["reward"])
            hits.append(out["collision"])
            plain.append((out["is_success"].float() - 1))
            td = out
        r, c, p = torch.cat(rewards), torch.cat(hits), torch.cat(plain)
        assert c.any(), "the bar should reach the puck within 40 steps"
        assert torch.equal(r, torch.where(c, ETA, p))


def episodes(n: int, T: int) -> TensorDict:
    """[n, T] episodes with ag_t = (t, 0, 0), the goal far away, a collision at steps 2 and 5 of the next obs."""
    t = torch.arange(T, dtype=torch.float32)[None, :, None].expand(n, T, 1)
    ag = torch.cat([t, torch.zeros(n, T, 2)], -1)
    ag_next = torch.cat([t + 1, torch.zeros(n, T, 2)], -1)
    done = torch.arange(T).eq(T - 1).expand(n, T)[..., None]
    hit = torch.isin(torch.arange(T), torch.tensor([2, 5])).expand(n, T)[..., None]
    goal = torch.full((n, T, 3), 100.0)
    return TensorDict({
        "observation": torch.randn(n, T, 4), "achieved_goal": ag, "desired_goal": goal, "action": torch.randn(n, T, 4),
        "step": t[..., 0].clone(),
        "next": {"observation": torch.randn(n, T, 4), "achieved_goal": ag_next, "desired_goal": goal.clone(),
                 "collision": hit, "reward": torch.where(hit, ETA, -1.0), "done": done.clone(),
                 "truncated": done.clone(), "terminated": torch.zeros(n, T, 1, dtype=torch.bool)},
    }, [n, T])


def test_her_reward_fn_keeps_eta_on_relabelled_collisions():
    T = 8
    t = CollisionPenaltyReward(ETA)
    rb = HindsightReplayBuffer(t.reward_fn, horizon=T, capacity_episodes=4, energy=False, batch_size=400)
    rb.extend_episodes(episodes(3, T))
    s = rb.sample()
    n_her = int(0.8 * 400)
    her, rest = s[:n_her], s[n_her:]
    hit = her["next", "collision"].squeeze(-1)
    reached = her["desired_goal"][:, 0] == her["next", "achieved_goal"][:, 0]   # goal = ag_{t+1}: at the goal
    r = her["next", "reward"].squeeze(-1)
    assert (r[hit] == ETA).all()
    assert (r[~hit & reached] == 0).all() and (r[~hit & ~reached] == -1).all()
    assert (hit & reached).any() and (~hit & reached).any()   # a collision at the relabelled goal still costs eta
    # rows that were not relabelled keep their stored reward
    assert torch.equal(rest["next", "reward"], torch.where(rest["next", "collision"], ETA, -1.0))
