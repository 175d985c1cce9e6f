"""State extension (eq. 13): box geometry by hand and by property, the stateful env path, the stateless path.

Layout as TorchRL's transform tests (``test/transforms/_transforms_common.py::TransformBase``): env checks with
``check_env_specs``, ``test_transform_no_env`` over batch shapes, compose, env (reset and step separately),
model, replay buffer, inverse.
"""
from __future__ import annotations

import math

import pytest
import torch
from hypothesis import example, given, settings
from hypothesis import strategies as st
from tensordict import TensorDict
from torch import nn
from torchrl.data import LazyTensorStorage, ReplayBuffer, TensorDictReplayBuffer
from torchrl.envs import Compose, SerialEnv, TransformedEnv
from torchrl.envs.utils import check_env_specs

from bbhgg.envs import make_env
from bbhgg.geometry import bearing, box_corners, box_distance, boxes_overlap, corner_distances
from bbhgg.transforms import ObstacleStateExtension
from bbhgg.transforms.state import (OBSTACLE_FEATURE_LAYOUT, OBSTACLE_FEATURE_LAYOUT_DEGREES, feature_size,
                                    obstacle_features)

F64 = torch.float64
LAYOUT = dict(OBSTACLE_FEATURE_LAYOUT)
LAYOUT_DEG = dict(OBSTACLE_FEATURE_LAYOUT_DEGREES)


def box(*v: float) -> torch.Tensor:
    return torch.tensor(v, dtype=F64)


def split(features: torch.Tensor, k: int, angle: str = "sincos") -> torch.Tensor:
    """``[*B, k * F]`` -> ``[*B, k, F]``."""
    return features.unflatten(-1, (k, feature_size(angle)))


# ------------------------------------------------------------------------------------- geometry by hand
class TestBoxGeometry:
    puck = box(0.0, 0.0, 1.0, 1.0)

    @pytest.mark.parametrize("other", [
        (2.0, 0.0, 1.0, 1.0),    # edges touch along x
        (0.0, -2.5, 0.5, 1.5),   # edges touch along y
        (2.0, 2.0, 1.0, 1.0),    # corners touch
        (0.5, 0.5, 1.0, 1.0),    # overlap
        (0.0, 0.0, 3.0, 3.0),    # one inside the other
    ])
    def test_touching_and_overlapping_give_zero(self, other):
        assert box_distance(self.puck, box(*other)) == 0.0
        assert boxes_overlap(self.puck, box(*other))

    @pytest.mark.parametrize("other,gap", [
        ((3.0, 0.0, 1.0, 1.0), 1.0),       # right, axis-aligned
        ((-3.5, 0.5, 0.5, 1.0), 2.0),      # left, overlapping in y
        ((0.0, -4.0, 1.0, 0.5), 2.5),      # below
        ((5.0, 6.0, 1.0, 1.0), 5.0),       # diagonal: gaps (3, 4)
        ((-2.5, 3.0, 0.5, 1.0), math.hypot(1.0, 1.0)),   # diagonal, upper left
    ])
    def test_separated_give_the_exact_gap(self, other, gap):
        assert box_distance(self.puck, box(*other)).item() == pytest.approx(gap, abs=1e-12)
        assert not boxes_overlap(self.puck, box(*other))

    def test_corners_in_order_lu_ld_ru_rd(self):
        c = box_corners(box(1.0, 2.0, 0.5, 0.25))
        assert c.tolist() == [[0.5, 2.25], [0.5, 1.75], [1.5, 2.25], [1.5, 1.75]]


# ------------------------------------------------------------------- features of hand-placed obstacles
# Obstacles around a puck at the origin, one per quadrant, each (x, y, hx, hy) = (+-2, +-1, 0.5, 0.25).
QUADRANTS = [(2.0, 1.0), (-2.0, 1.0), (-2.0, -1.0), (2.0, -1.0)]
DEGREES = [math.degrees(math.atan2(1, 2)), 180 - math.degrees(math.atan2(1, 2)),
           180 + math.degrees(math.atan2(1, 2)), 360 - math.degrees(math.atan2(1, 2))]


def quadrant_scene() -> tuple[torch.Tensor, torch.Tensor]:
    puck = box(0.0, 0.0, 0.1, 0.1)
    obst = torch.tensor([[x, y, 0.5, 0.25] for x, y in QUADRANTS], dtype=F64)
    return puck, obst


class TestObstacleFeatures:
    def test_layout_covers_every_element_once(self):
        for layout, width in ((OBSTACLE_FEATURE_LAYOUT, 11), (OBSTACLE_FEATURE_LAYOUT_DEGREES, 10)):
            covered = [i for _, s in layout for i in range(width)[s]]
            assert covered == list(range(width))
        assert feature_size() == 11 and feature_size("degrees") == 10

    @pytest.mark.parametrize("q", range(4))
    def test_corner_distances_and_angle_by_quadrant(self, q):
        puck, obst = quadrant_scene()
        f = split(obstacle_features(puck, obst), 4)[q]
        x, y = QUADRANTS[q]
        corners = [(x - 0.5, y + 0.25), (x - 0.5, y - 0.25), (x + 0.5, y + 0.25), (x + 0.5, y - 0.25)]
        torch.testing.assert_close(f[LAYOUT["corner_dist"]], torch.tensor([math.hypot(*c) for c in corners], dtype=F64))
        torch.testing.assert_close(f[LAYOUT["pos"]], torch.tensor([x, y], dtype=F64))
        torch.testing.assert_close(f[LAYOUT["min_dist"]], torch.tensor([math.hypot(2 - 0.6, 1 - 0.35)], dtype=F64))
        a = math.radians(DEGREES[q])
        torch.testing.assert_close(f[LAYOUT["angle"]], torch.tensor([math.sin(a), math.cos(a)], dtype=F64))
        # signs of (sin, cos) follow the quadrant: no wrap-around, unlike the raw degrees
        assert (f[LAYOUT["angle"]].sign() == torch.tensor([math.copysign(1, y), math.copysign(1, x)], dtype=F64)).all()
        fd = split(obstacle_features(puck, obst, angle="degrees"), 4, "degrees")[q]
        assert fd[LAYOUT_DEG["angle_deg"]].item() == pytest.approx(DEGREES[q], abs=1e-9)
        torch.testing.assert_close(fd[:9], f[:9])

    @pytest.mark.parametrize("xy,deg", [((1.0, 0.0), 0.0), ((0.0, 1.0), 90.0), ((-1.0, 0.0), 180.0),
                                        ((0.0, -1.0), 270.0), ((1.0, -1e-12), 360.0 - 5.7e-11)])
    def test_raw_degrees_are_in_0_360(self, xy, deg):
        f = obstacle_features(box(0.0, 0.0, 0.1, 0.1), box(*xy, 0.1, 0.1)[None], angle="degrees")
        assert 0.0 <= f[9].item() < 360.0
        assert f[9].item() == pytest.approx(deg, abs=1e-6)

    def test_raw_degrees_never_reach_360_in_float32(self):
        puck, bar = torch.tensor([0.0, 0.0, 0.1, 0.1]), torch.tensor([[1.0, -1e-7, 0.1, 0.1]])
        f = obstacle_features(puck, bar, angle="degrees")
        assert f[9].item() == 0.0   # 360 - 5.7e-6 rounds to 360 in float32, which is 0

    def test_velocity_from_previous_boxes(self):
        puck, obst = quadrant_scene()
        prev = obst.clone()
        prev[:, 0] -= 0.02
        prev[2, 1] += 0.04
        f = split(obstacle_features(puck, obst, prev, dt=0.02), 4)
        expect = torch.tensor([[1.0, 0.0], [1.0, 0.0], [1.0, -2.0], [1.0, 0.0]], dtype=F64)
        torch.testing.assert_close(f[..., LAYOUT["vel"]], expect)
        assert (split(obstacle_features(puck, obst), 4)[..., LAYOUT["vel"]] == 0).all()

    def test_no_obstacle_gives_a_zero_wide_feature(self):
        assert obstacle_features(torch.zeros(5, 4), torch.zeros(5, 0, 4)).shape == (5, 0)

    def test_batched_equals_one_by_one(self):
        g = torch.Generator().manual_seed(0)
        puck = torch.rand(6, 4, 4, generator=g, dtype=F64)
        obst = torch.rand(6, 4, 3, 4, generator=g, dtype=F64)
        prev = torch.rand(6, 4, 3, 4, generator=g, dtype=F64)
        batched = obstacle_features(puck, obst, prev, dt=0.04)
        for i in range(6):
            for j in range(4):
                one = obstacle_features(puck[i, j], obst[i, j], prev[i, j], dt=0.04)
                torch.testing.assert_close(batched[i, j], one)

    def test_bad_arguments(self):
        with pytest.raises(ValueError, match="angle"):
            obstacle_features(torch.zeros(4), torch.zeros(1, 4), angle="radians")
        with pytest.raises(ValueError, match="dt"):
            obstacle_features(torch.zeros(4), torch.zeros(1, 4), torch.zeros(1, 4))
        with pytest.raises(ValueError, match="dt"):
            ObstacleStateExtension(dt=0.0)
        with pytest.raises(ValueError, match="shape|expected"):
            obstacle_features(torch.zeros(2, 4), torch.zeros(3, 1, 4))
        for cap in (0.0, -1.0, float("inf"), float("nan")):
            with pytest.raises(ValueError, match="max_distance"):
                obstacle_features(torch.zeros(4), torch.zeros(1, 4), max_distance=cap)
            with pytest.raises(ValueError, match="max_distance"):
                ObstacleStateExtension(max_distance=cap)

    @pytest.mark.parametrize("angle", ["sincos", "degrees"])
    def test_max_distance_caps_only_the_distances(self, angle):
        from bbhgg.transforms.perception import NOT_VISIBLE_BOX

        g = torch.Generator().manual_seed(3)
        puck = torch.rand(64, 4, generator=g, dtype=F64) * torch.tensor([2.0, 2.0, 0.05, 0.05], dtype=F64)
        puck[::4] = torch.tensor(NOT_VISIBLE_BOX, dtype=F64)        # every fourth puck unseen, ~140 m away
        obst = torch.rand(64, 2, 4, generator=g, dtype=F64) * torch.tensor([2.0, 2.0, 0.2, 0.2], dtype=F64)
        prev = obst + 0.01
        free = split(obstacle_features(puck, obst, prev, dt=0.04, angle=angle), 2, angle)
        capped = split(obstacle_features(puck, obst, prev, dt=0.04, angle=angle, max_distance=0.5), 2, angle)
        dist = slice(4, 9)
        torch.testing.assert_close(capped[..., dist], free[..., dist].clamp_max(0.5))
        keep = [i for i in range(feature_size(angle)) if not 4 <= i < 9]   # positions, velocities, angle: as they were
        torch.testing.assert_close(capped[..., keep], free[..., keep])
        assert (free[::4, :, dist] > 100).all() and (capped[::4, :, dist] == 0.5).all()
        assert 0 < (capped[..., dist] < 0.5).float().mean() < 1                # and the near ones stay exact


# --------------------------------------------------------------------------------- property tests
coord = st.floats(-10.0, 10.0, allow_nan=False, allow_subnormal=True)
half = st.floats(0.0, 5.0, allow_nan=False)
boxes = st.tuples(coord, coord, half, half)


def overlap_ref(a, b) -> bool:
    return abs(a[0] - b[0]) <= a[2] + b[2] and abs(a[1] - b[1]) <= a[3] + b[3]


@settings(max_examples=300, deadline=None)
@given(boxes, boxes)
@example((0.0, 0.0, 1.0, 1.0), (2.0, 2.0, 1.0, 1.0))          # corners touch
@example((0.0, 0.0, 0.5, 0.5), (1.0 + 1e-300, 0.0, 0.5, 0.5))  # a gap whose square underflows
@example((0.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 0.0))          # two points on each other
def test_box_distance_invariants(a, b):
    ta, tb = box(*a), box(*b)
    d = box_distance(ta, tb)
    assert d >= 0
    assert box_distance(tb, ta) == d                                         # swap the boxes
    assert box_distance(ta[[1, 0, 3, 2]], tb[[1, 0, 3, 2]]) == d               # swap x and y in both
    assert bool(d == 0) == overlap_ref(a, b) == bool(boxes_overlap(ta, tb))   # zero iff overlap or touch
    # the puck centre lies in the puck box, the corners in the obstacle box: no corner is nearer than d
    assert (corner_distances(ta[:2], tb) >= d - 1e-9).all()


@settings(max_examples=100, deadline=None)
@given(boxes, boxes)
def test_features_match_the_geometry_helpers(a, b):
    """The transform's fused feature ops agree with bbhgg.geometry, d_i exactly (zero iff overlap)."""
    f = obstacle_features(box(*a), box(*b)[None])
    assert f[4] == box_distance(box(*a), box(*b))
    torch.testing.assert_close(f[5:9], corner_distances(box(*a)[:2], box(*b)))
    torch.testing.assert_close(f[:2], box(*b)[:2])


@settings(max_examples=100, deadline=None)
@given(boxes, boxes)
def test_angle_encodings_agree(a, b):
    f = obstacle_features(box(*a), box(*b)[None])
    fd = obstacle_features(box(*a), box(*b)[None], angle="degrees")
    sin, cos = f[9].item(), f[10].item()
    assert sin * sin + cos * cos == pytest.approx(1.0)
    assert 0.0 <= fd[9].item() < 360.0
    rad = math.radians(fd[9].item())
    assert math.sin(rad) == pytest.approx(sin, abs=1e-9) and math.cos(rad) == pytest.approx(cos, abs=1e-9)
    assert bearing(box(*a), box(*b)).item() == pytest.approx(math.atan2(b[1] - a[1], b[0] - a[0]))


# --------------------------------------------------------------------- the transform, TorchRL style
def transitions(batch: tuple[int, ...], k: int = 2, prev: bool = False) -> TensorDict:
    g = torch.Generator().manual_seed(1)
    root = {"object_box": torch.rand(*batch, 4, generator=g), "obstacle_boxes": torch.rand(*batch, k, 4, generator=g)}
    nxt = {"object_box": torch.rand(*batch, 4, generator=g), "obstacle_boxes": torch.rand(*batch, k, 4, generator=g)}
    if prev:
        root["prev_obstacle_boxes"] = torch.rand(*batch, k, 4, generator=g)
    return TensorDict({**root, "next": nxt}, batch)


def env_of(task: str, n: int = 2, **kwargs) -> TransformedEnv:
    return TransformedEnv(make_env(task, n, seed=0), ObstacleStateExtension(**kwargs))


class TestObstacleStateExtension:
    @pytest.mark.parametrize("task,k", [("FetchMovingObstacle", 1), ("FetchMovingCom", 3), ("FetchPush", 0)])
    def test_single_trans_env_check(self, task, k):
        env = env_of(task)
        check_env_specs(env)
        spec = env.observation_spec["obstacle_features"]
        assert spec.shape == (2, 11 * k) and spec.dtype == torch.float32
        assert env.transform.dt is None and env.transform._env_dt() == env.base_env.control_dt  # from the env
        assert env.reset()["obstacle_features"].shape == (2, 11 * k)

    def test_max_distance_on_an_env_and_offline(self):
        """On an env the cap holds at reset and at every step, and the stateless path recomputes the same features."""
        env = env_of("FetchMovingObstacle", 4, max_distance=0.15)
        check_env_specs(env)
        data = env.rollout(20, break_when_any_done=False)
        dist = split(data["next", "obstacle_features"], 1)[..., 4:9]
        assert (dist <= 0.15).all() and (dist == 0.15).any() and (dist < 0.15).any()
        assert (split(data["obstacle_features"], 1)[..., 4:9] <= 0.15).all()
        again = ObstacleStateExtension(dt=env.base_env.control_dt, max_distance=0.15)(data.exclude("obstacle_features"))
        torch.testing.assert_close(again["next", "obstacle_features"], data["next", "obstacle_features"])
        assert "max_distance=0.15" in repr(env.transform)

    def test_degrees_spec(self):
        env = env_of("FetchMovingCom", angle="degrees")
        check_env_specs(env)
        assert env.observation_spec["obstacle_features"].shape == (2, 30)

    def test_trans_serial_env_check(self):
        """Around a SerialEnv: batch [2, 1], and dt must be given (the SerialEnv has no control_dt)."""
        env = TransformedEnv(SerialEnv(2, lambda: make_env("FetchMovingObstacle", 1, seed=0)),
                             ObstacleStateExtension(dt=0.02))
        try:
            check_env_specs(env)
            td = env.rand_step(env.reset())
            assert td["next", "obstacle_features"].shape == (2, 1, 11)
        finally:
            env.close()

    @pytest.mark.parametrize("batch", [(), (4,), (6, 4)])
    @pytest.mark.parametrize("with_prev", [False, True])
    def test_transform_no_env(self, batch, with_prev):
        td = transitions(batch, prev=with_prev)
        t = ObstacleStateExtension(dt=0.04)
        out = t(td.clone())
        nxt = obstacle_features(td["next", "object_box"], td["next", "obstacle_boxes"], td["obstacle_boxes"], dt=0.04)
        torch.testing.assert_close(out["next", "obstacle_features"], nxt)
        prev = td["prev_obstacle_boxes"] if with_prev else None
        root = obstacle_features(td["object_box"], td["obstacle_boxes"], prev, dt=0.04)
        torch.testing.assert_close(out["obstacle_features"], root)
        assert out["obstacle_features"].shape == (*batch, 22)
        if not with_prev:
            assert (split(out["obstacle_features"], 2)[..., LAYOUT["vel"]] == 0).all()

    def test_transform_no_env_needs_dt_only_for_velocities(self):
        td = transitions((3,))
        t = ObstacleStateExtension()
        with pytest.raises(ValueError, match="dt"):
            t(td.clone())
        t(td.exclude("next"))   # a lone observation: no previous boxes, no dt needed
        with pytest.raises(KeyError):
            t(TensorDict({"observation": torch.zeros(3, 2)}, [3]))

    def test_transform_compose(self):
        td = transitions((4,))
        out = Compose(ObstacleStateExtension(dt=0.02))(td.clone())
        alone = ObstacleStateExtension(dt=0.02)(td.clone())
        torch.testing.assert_close(out["next", "obstacle_features"], alone["next", "obstacle_features"])

    def test_transform_model(self):
        td = transitions((4,))
        out = nn.Sequential(ObstacleStateExtension(dt=0.02))(td.clone())
        assert out["obstacle_features"].shape == (4, 22)

    def test_transform_inverse(self):
        pytest.skip("no inverse: the transform only adds an observation")

    def test_transform_env_reset_and_step(self):
        env = env_of("FetchMovingCom")
        dt = env.base_env.control_dt
        td = env.reset()
        f0 = split(td["obstacle_features"], 3)
        assert (f0[..., LAYOUT["vel"]] == 0).all()
        torch.testing.assert_close(td["obstacle_features"], obstacle_features(td["object_box"], td["obstacle_boxes"]))
        td = env.rand_step(td)
        expect = obstacle_features(td["next", "object_box"], td["next", "obstacle_boxes"], td["obstacle_boxes"], dt=dt)
        torch.testing.assert_close(td["next", "obstacle_features"], expect)
        v = split(td["next", "obstacle_features"], 3)[..., LAYOUT["vel"]]
        assert (v[:, 0, 0].abs() > 0.1).all() and (v[:, 1:] == 0).all()   # the blue bar moves, the walls stand

    def test_partial_reset_zeroes_only_reset_envs(self):
        env = env_of("FetchMovingObstacle", 3)
        dt = env.base_env.control_dt
        td = env.reset()
        for _ in range(3):
            td = env.rand_step(td)
            last = td["next"].clone()
            td = td["next"]
        mask = torch.tensor([[True], [False], [True]])
        vel_before = env.transform._vel.clone()
        reset = env.reset(TensorDict({"_reset": mask}, [3]))
        assert (split(reset["obstacle_features"], 1)[[0, 2]][..., LAYOUT["vel"]] == 0).all()
        # (TorchRL's EnvBase.reset zeroes the output rows that were not reset; the state of env 1 is kept)
        assert (env.transform._vel[[0, 2]] == 0).all()
        torch.testing.assert_close(env.transform._vel[1], vel_before[1])
        assert (vel_before[1, 0, 0].abs() > 0.1).all()
        # next step: the reset envs measure from their reset positions, the other from its last step
        rows = mask.squeeze(-1)
        inp = last.clone()
        inp[rows] = reset[rows]
        td = env.rand_step(inp)
        expect = obstacle_features(td["next", "object_box"], td["next", "obstacle_boxes"], inp["obstacle_boxes"], dt=dt)
        torch.testing.assert_close(td["next", "obstacle_features"], expect)
        assert (split(td["next", "obstacle_features"], 1)[..., LAYOUT["vel"]].abs()[:, 0, 0] > 0.1).all()

    def test_auto_reset_rollout(self):
        """A rollout past the horizon: the step after each reset has the velocity from the reset positions."""
        env = env_of("FetchPush", 2)
        ro = env.rollout(60, break_when_any_done=False)   # horizon 50: one auto-reset
        assert ro["next", "obstacle_features"].shape == (2, 60, 0)
        env = env_of("FetchMovingObstacle", 2)
        ro = env.rollout(3, break_when_any_done=False)
        expect = obstacle_features(ro["next", "object_box"], ro["next", "obstacle_boxes"], ro["obstacle_boxes"],
                                   dt=env.base_env.control_dt)
        torch.testing.assert_close(ro["next", "obstacle_features"], expect)
        torch.testing.assert_close(ro["obstacle_features"][:, 1:], ro["next", "obstacle_features"][:, :-1])

    def test_clone_keeps_its_own_state(self):
        t = ObstacleStateExtension(dt=0.02)
        env = TransformedEnv(make_env("FetchMovingObstacle", 2, seed=0), t)
        td = env.rand_step(env.reset())
        c = t.clone()
        prev = t._prev_pos
        env.rand_step(td["next"])
        assert c._prev_pos is prev and t._prev_pos is not prev
        assert "_prev_pos" not in t.state_dict()

    def test_clone_on_another_env_takes_its_dt(self):
        t = ObstacleStateExtension()
        TransformedEnv(make_env("FetchMovingObstacle", 2, seed=0), t).rollout(2)
        other = TransformedEnv(make_env("FetchMovingCom", 2, seed=0), t.clone())
        td = other.rand_step(other.reset())
        assert t._env_dt() == 0.02 and other.transform._env_dt() == 0.04
        expect = obstacle_features(td["next", "object_box"], td["next", "obstacle_boxes"], td["obstacle_boxes"], dt=0.04)
        torch.testing.assert_close(td["next", "obstacle_features"], expect)

    @pytest.mark.parametrize("rbtype", [ReplayBuffer, TensorDictReplayBuffer])
    def test_transform_rb(self, rbtype):
        env = env_of("FetchMovingObstacle", 2)
        ro = env.rollout(5)                                   # [2, 5] with exact features at both levels
        data = ro.reshape(-1)
        # (a) stored features survive extend + sample
        rb = rbtype(storage=LazyTensorStorage(20), batch_size=6)
        rb.extend(data)
        s = rb.sample()
        expect = obstacle_features(s["next", "object_box"], s["next", "obstacle_boxes"], s["obstacle_boxes"], dt=0.02)
        torch.testing.assert_close(s["next", "obstacle_features"], expect)
        # (b) recomputed by an RB transform from boxes alone (root velocity from prev_obstacle_boxes)
        prev = torch.cat([ro["obstacle_boxes"][:, :1], ro["obstacle_boxes"][:, :-1]], dim=1)
        bare = ro.exclude("obstacle_features", ("next", "obstacle_features")).set("prev_obstacle_boxes", prev)
        rb = rbtype(storage=LazyTensorStorage(20), batch_size=10, transform=ObstacleStateExtension(dt=0.02))
        rb.extend(bare.reshape(-1))
        s = rb[torch.arange(10)]
        torch.testing.assert_close(s["obstacle_features"], data["obstacle_features"])
        torch.testing.assert_close(s["next", "obstacle_features"], data["next", "obstacle_features"])


@pytest.mark.parametrize("angle", ["sincos", "degrees"])
@pytest.mark.parametrize("shape", [(), (7,), (3, 5)])
@pytest.mark.parametrize("k", [0, 1, 3])
def test_numpy_path_equals_torch_ops(angle, shape, k):
    """The CPU fast path (numpy views) gives the torch ops' features, for any batch shape and obstacle count."""
    from bbhgg.transforms.state import _features, _features_numpy, _features_torch

    g = torch.Generator().manual_seed(k + len(shape))
    puck = torch.rand(*shape, 4, generator=g)
    obst = torch.rand(*shape, k, 4, generator=g)
    vel = torch.randn(*shape, k, 2, generator=g)
    for cap in (None, 0.5):
        a, b = _features_numpy(puck, obst, vel, angle, cap), _features_torch(puck, obst, vel, angle, cap)
        assert a.shape == b.shape and a.dtype == b.dtype
        torch.testing.assert_close(a, b, rtol=1e-5, atol=1e-4 if angle == "degrees" else 1e-6)
    # autograd inputs take the torch ops, so gradients flow
    p = puck.clone().requires_grad_(True)
    _features(p, obst, vel, angle).sum().backward()
    assert p.grad is not None
