"""HGG: the matching finds the known optimum, the graph variant routes around walls, pool, stop rule, transform."""
from __future__ import annotations

import itertools

import numpy as np
import pytest
import torch
from tensordict import TensorDict
from torchrl.envs import TransformedEnv

from bbhgg.envs import make_env
from bbhgg.graph import GridDistance
from bbhgg.hgg import HGGSampler, TrajectoryPool
from bbhgg.transforms import HGGGoalTransform


def zero_value(td):
    return torch.zeros(td.shape[0])


def make_pool(trajs, capacity=50):
    pool = TrajectoryPool(capacity, min_motion=0.0)
    ag = torch.as_tensor(np.asarray(trajs), dtype=torch.float32)
    pool.extend(ag, TensorDict({"observation": torch.zeros(len(trajs), 2)}, [len(trajs)]))
    return pool


def brute_force(sampler, init_achieved, desired):
    """Minimum total cost over all injective assignments of targets to pool entries, by enumeration."""
    ach = sampler.pool.achieved.double()
    n, k = ach.shape[0], desired.shape[0]
    d = torch.cdist(ach.reshape(-1, 3), desired.double()).reshape(n, -1, k)
    w = sampler.c * torch.cdist(ach[:, 0], init_achieved.double()) + d.min(1).values   # [n, k]
    return min(sum(float(w[p[j], j]) for j in range(k)) for p in itertools.permutations(range(n), k))


def test_matching_finds_the_known_optimum():
    rng = np.random.default_rng(0)
    trajs = np.cumsum(rng.normal(0, 0.05, size=(6, 5, 3)), axis=1)
    pool = make_pool(trajs)
    sampler = HGGSampler(pool, zero_value, noise=0.0, value_weight=0.0)
    init = torch.as_tensor(rng.normal(0, 0.05, size=(4, 3)), dtype=torch.float32)
    desired = torch.as_tensor(rng.normal(0, 0.2, size=(4, 3)), dtype=torch.float32)
    goals = sampler.match(init, desired)
    assert sampler.last_cost == pytest.approx(brute_force(sampler, init, desired), abs=1e-9)
    # every goal is a point of some pool trajectory, and distinct targets got distinct trajectories
    pts = pool.achieved.reshape(-1, 3)
    owner = torch.cdist(goals.double(), pts.double()).argmin(1) // 5
    assert torch.cdist(goals.double(), pts.double()).min(1).values.max() < 1e-6
    assert len(set(owner.tolist())) == 4


def test_hand_made_pool_picks_the_closest_reachable_points():
    # two trajectories from the origin: one along +x, one along +y; targets far along +y and +x
    trajs = np.zeros((2, 4, 3))
    trajs[0, :, 0] = [0.0, 0.1, 0.2, 0.3]
    trajs[1, :, 1] = [0.0, 0.1, 0.2, 0.3]
    sampler = HGGSampler(make_pool(trajs), zero_value, noise=0.0, value_weight=0.0)
    goals = sampler.match(torch.zeros(2, 3), torch.tensor([[0.0, 0.5, 0.0], [0.5, 0.0, 0.0]]))
    torch.testing.assert_close(goals, torch.tensor([[0.0, 0.3, 0.0], [0.3, 0.0, 0.0]]))


def test_value_term_breaks_ties_towards_valuable_points():
    trajs = np.zeros((1, 3, 3))
    trajs[0, :, 0] = [0.0, 0.1, 0.2]
    # target equidistant from points 0.1 and 0.2 (at 0.15); V prefers the first
    value = lambda td: -(td["desired_goal"][:, 0] > 0.15).float() * 10  # noqa: E731
    sampler = HGGSampler(make_pool(trajs), value, noise=0.0, value_weight=0.01)
    goal = sampler.match(torch.zeros(1, 3), torch.tensor([[0.15, 0.0, 0.0]]))
    torch.testing.assert_close(goal, torch.tensor([[0.1, 0.0, 0.0]]))


def test_graph_distance_routes_around_a_wall():
    # field [0, 1]^2; a wall at x = 0.5 from y = 0 to y = 0.8; the goal is at (0.8, 0.1), right of the wall
    wall = np.array([[0.5, 0.4, 0.02, 0.4]])
    graph = GridDistance((0.5, 0.5), (0.5, 0.5), wall, grid_size=51)
    a = np.zeros((4, 3))
    a[:, 0] = [0.1, 0.2, 0.3, 0.4]
    a[:, 1] = 0.1          # A: ends at (0.4, 0.1), just left of the wall: Euclidean-close, graph-far
    b = np.zeros((4, 3))
    b[:, 0] = [0.1, 0.2, 0.2, 0.2]
    b[:, 1] = [0.1, 0.4, 0.7, 0.95]  # B: ends at (0.2, 0.95), above the wall's end: Euclidean-far, graph-closer
    pool = make_pool([a, b])
    desired = torch.tensor([[0.8, 0.1, 0.0]])
    init = torch.tensor([[0.1, 0.1, 0.0]])
    euclid = HGGSampler(pool, zero_value, noise=0.0, value_weight=0.0).match(init, desired)
    routed = HGGSampler(pool, zero_value, distance=graph, noise=0.0, value_weight=0.0).match(init, desired)
    torch.testing.assert_close(euclid, torch.tensor([[0.4, 0.1, 0.0]]))   # A's end, behind the wall
    # the graph variant picks B's point with the shortest path round the wall's free end
    d_b = torch.as_tensor(graph(torch.as_tensor(b[:, :2]), torch.tensor([[0.8, 0.1]], dtype=torch.float64)))
    torch.testing.assert_close(routed[0].double(), torch.as_tensor(b[int(d_b.argmin())]), atol=1e-6, rtol=0)
    assert float(graph(np.array([0.4, 0.1]), np.array([0.8, 0.1]))) > 1.5 * 0.4  # the wall makes A's end far


def test_small_pool_is_padded_and_empty_pool_falls_back():
    trajs = np.zeros((1, 3, 3))
    trajs[0, :, 0] = [0.0, 0.1, 0.2]
    sampler = HGGSampler(make_pool(trajs), zero_value, noise=0.0, value_weight=0.0)
    goals = sampler.match(torch.zeros(3, 3), torch.full((3, 3), 0.5))
    assert goals.shape == (3, 3) and torch.isfinite(goals).all()
    empty = HGGSampler(TrajectoryPool(10), zero_value, noise=0.0)
    desired = torch.rand(3, 3)
    torch.testing.assert_close(empty.sample(torch.zeros(3, 3), desired), desired)
    assert not empty.last_matched


def test_noise_only_on_xy():
    trajs = np.zeros((1, 3, 3))
    trajs[0, :, 0] = [0.0, 0.1, 0.2]
    s = HGGSampler(make_pool(trajs), zero_value, noise=0.05, value_weight=0.0,
                   generator=torch.Generator().manual_seed(0))
    g = torch.stack([s.sample(torch.zeros(1, 3), torch.tensor([[0.2, 0.0, 0.0]]))[0] for _ in range(400)])
    assert (g[:, 2] == 0).all()
    assert g[:, 0].std() == pytest.approx(0.05, rel=0.15) and g[:, 1].mean().abs() < 0.01


def test_state_dict_carries_the_noise_generator():
    """A sampler restored from a state draws the noise the saved one would have drawn next (resume)."""
    trajs = np.zeros((1, 3, 3))
    trajs[0, :, 0] = [0.0, 0.1, 0.2]
    make = lambda seed: HGGSampler(make_pool(trajs), zero_value, noise=0.05, value_weight=0.0,  # noqa: E731
                                   generator=torch.Generator().manual_seed(seed))
    a, b = make(0), make(1)
    init, desired = torch.zeros(1, 3), torch.tensor([[0.2, 0.0, 0.0]])
    a.sample(init, desired)
    b.load_state_dict(a.state_dict())
    torch.testing.assert_close(a.sample(init, desired), b.sample(init, desired), rtol=0, atol=0)
    old = a.state_dict()
    del old["generator"]                              # a checkpoint written before the generator was saved
    make(2).load_state_dict(old)


def test_pool_ring_filter_and_state():
    pool = TrajectoryPool(3, min_motion=0.01)
    for i in range(5):
        ag = torch.zeros(2, 4, 3)
        ag[0, -1, 0] = 0.1 * (i + 1)  # moves: kept
        ag[1, -1, 0] = 0.005           # below the movement filter: dropped
        assert pool.extend(ag, TensorDict({"observation": torch.full((2, 1), float(i))}, [2])) == 1
    assert len(pool) == 3
    torch.testing.assert_close(pool.achieved[:, -1, 0], torch.tensor([0.3, 0.4, 0.5]))
    torch.testing.assert_close(pool.init["observation"][:, 0], torch.tensor([2.0, 3.0, 4.0]))
    other = TrajectoryPool(3)
    other.load_state_dict(pool.state_dict())
    torch.testing.assert_close(other.achieved, pool.achieved)


def test_stop_rule():
    trajs = np.zeros((1, 3, 3))
    trajs[0, :, 0] = [0.0, 0.1, 0.2]
    s = HGGSampler(make_pool(trajs), zero_value, noise=0.0, stop_threshold=0.3)
    targets = torch.zeros(10, 3)
    s.sample(torch.zeros(10, 3), targets)
    far = torch.full((10, 3), 1.0)
    far[:3] = 0.0                                          # 30 % near: not more than the threshold
    assert s.update_stop(far, targets)
    far[3] = 0.0                                           # 40 % near: stop
    assert not s.update_stop(far, targets)
    torch.testing.assert_close(s.sample(torch.zeros(10, 3), targets), targets)


def test_transform_hands_goals_to_the_env():
    trajs = np.zeros((1, 3, 3))
    trajs[0] = [[1.30, 0.75, 0.425], [1.35, 0.75, 0.425], [1.40, 0.75, 0.425]]
    sampler = HGGSampler(make_pool(trajs), zero_value, noise=0.0, value_weight=0.0)
    env = TransformedEnv(make_env("FetchPush", 3, seed=0), HGGGoalTransform(sampler))
    td = env.reset()
    # every env pursues a point of the pool (noise 0), and the env's step uses that goal (the goal protocol)
    pts = sampler.pool.achieved.reshape(-1, 3).double()
    assert torch.cdist(td["desired_goal"].double(), pts).min(1).values.max() < 1e-6
    td = env.step(td.set("action", torch.zeros(3, 4)))
    torch.testing.assert_close(td["next", "desired_goal"], td["desired_goal"])
    np.testing.assert_allclose(env.base_env.get_state()["goal"], td["desired_goal"].double().numpy(), atol=1e-6)
    d = (td["next", "achieved_goal"] - td["desired_goal"]).norm(dim=-1, keepdim=True)
    assert torch.equal(td["next", "reward"], (d < 0.05).float() - 1)
    # disabled: the env's own goals pass through
    env2 = TransformedEnv(make_env("FetchPush", 3, seed=0), HGGGoalTransform(sampler, enabled=False))
    ref = make_env("FetchPush", 3, seed=0).reset()
    torch.testing.assert_close(env2.reset()["desired_goal"], ref["desired_goal"])
    assert env2.transform.last_goals is None


def test_transform_composes_with_a_collector():
    from torchrl.collectors import Collector

    trajs = np.zeros((2, 3, 3))
    trajs[:, :, 0] = [1.30, 1.35, 1.40]
    trajs[:, :, 1] = 0.75
    trajs[:, :, 2] = 0.425
    sampler = HGGSampler(make_pool(trajs), zero_value, noise=0.0, value_weight=0.0)
    transform = HGGGoalTransform(sampler)
    env = TransformedEnv(make_env("FetchPush", 2, seed=0), transform)
    col = Collector(env, None, frames_per_batch=2 * 50, total_frames=2 * 100)
    for batch in col:
        # every episode of the batch pursues the goal HGG matched at its reset
        goals = batch["desired_goal"][:, 0]
        assert (batch["desired_goal"] == goals[:, None]).all()
        assert torch.cdist(goals.double(), sampler.pool.achieved.reshape(-1, 3).double()).min(1).values.max() < 1e-6
    col.shutdown()


def test_value_pruning_is_exact():
    """Evaluating V only where a point can still win gives the same goals as evaluating it everywhere."""
    rng = np.random.default_rng(3)
    trajs = np.cumsum(rng.normal(0, 0.1, size=(40, 11, 3)), axis=1)
    pool = make_pool(trajs)
    w = torch.as_tensor(rng.normal(size=3), dtype=torch.float32)
    value = lambda td: (-50 * torch.sigmoid(td["desired_goal"] @ w)).clamp(-50, 0)  # noqa: E731
    init = torch.as_tensor(rng.normal(0, 0.05, size=(8, 3)), dtype=torch.float32)
    desired = torch.as_tensor(rng.normal(0, 0.3, size=(8, 3)), dtype=torch.float32)
    full = HGGSampler(pool, value, noise=0.0, value_weight=0.002, value_bf16=False)
    pruned = HGGSampler(pool, value, noise=0.0, value_weight=0.002, value_bf16=False, value_range=(-50.0, 0.0))
    torch.testing.assert_close(pruned.match(init, desired), full.match(init, desired))
    assert pruned.last_cost == pytest.approx(full.last_cost)
    assert pruned.last_value_fraction < 1.0
