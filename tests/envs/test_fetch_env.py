"""Tests of the batched Fetch tasks (issue 2): specs, motion, layouts, success, collisions, pixels, resets."""
from __future__ import annotations

import mujoco
import numpy as np
import pytest
import torch
from torchrl.envs.utils import check_env_specs

from bbhgg.envs import OBSERVATION_LAYOUT, FetchObstacleEnv, make_env, task_names

TASKS = task_names()
OBSTACLE_TASKS = [t for t in TASKS if t != "FetchPush"]

# The task table (paper Tables II-IV, docs/design.md), written out independently of bbhgg.envs.tasks to check it.
EXPECTED = {
    "FetchMovingObstacle": dict(T=100, dt=0.02, start=((1.30, 0.93), (0.02, 0.02)), goal=(((1.30, 0.57),), (0.02, 0.02)),
                                obstacles=[((1.30, 0.75), (0.09, 0.03, 0.025), 0, (1.14, 1.46), np.linspace(1.0, 1.5, 10))]),
    "FetchMovingCom": dict(T=100, dt=0.04, start=((1.10, 0.65), (0.02, 0.02)), goal=(((1.40, 0.70),), (0.03, 0.03)),
                           obstacles=[((None, 0.872), (0.09, 0.03, 0.025), 0, (1.33, 1.46), np.linspace(0.3, 0.5, 20)),
                                      ((1.30, 0.51), (0.30, 0.02, 0.04), None, None, None),
                                      ((1.185, 0.68), (0.02, 0.15, 0.04), None, None, None)]),
    "FetchDoubleObstacle": dict(T=100, dt=0.04, start=((1.30, 0.94), (0.02, 0.02)), goal=(((1.30, 0.565),), (0.02, 0.015)),
                                obstacles=[((None, 0.66), (0.10, 0.02, 0.035), 0, (1.15, 1.45), np.linspace(0.6, 1.1, 30)),
                                           ((None, 0.84), (0.10, 0.02, 0.035), 0, (1.15, 1.45), np.linspace(0.6, 1.1, 30))]),
    "FetchSlideObstacle": dict(T=50, dt=0.04, start=((1.11, 0.75), (0.02, 0.05)),
                               goal=(((1.65, 1.12), (1.65, 0.38)), (0.08, 0.05)),
                               obstacles=[((1.26, None), (0.04, 0.17, 0.10), 1, (0.48, 1.02), np.linspace(0.9, 1.2, 30))]),
    "FetchPush": dict(T=50, dt=0.04, start=((1.342, 0.749), (0.15, 0.15)), goal=(((1.342, 0.749),), (0.15, 0.15)), obstacles=[]),
}
MM = 1e-3


@pytest.fixture(scope="module")
def envs():
    cache = {}

    def get(task, n=8, **kw):
        key = (task, n, tuple(sorted(kw.items())))
        if key not in cache:
            cache[key] = make_env(task, n, seed=0, **kw)
        return cache[key]

    return get


def zeros(env):
    return torch.zeros(env.n_envs, 4)


def run(env, actions):
    td = env.reset()
    out = []
    for a in actions:
        td = env.step(td.set("action", a))
        out.append(td["next"].clone())
        td = td["next"]
    return torch.stack(out, dim=1)


@pytest.mark.parametrize("task", TASKS)
@pytest.mark.parametrize("from_pixels", [False, True])
def test_check_env_specs(task, from_pixels):
    env = make_env(task, 2, seed=1, from_pixels=from_pixels)
    check_env_specs(env)
    td = env.reset()
    assert td["observation"].shape == (2, 25)
    assert td["obstacle_boxes"].shape == (2, env.n_obstacles, 4)
    if from_pixels:
        assert td["pixels"].shape == (2, 64, 64, 3) and td["pixels"].dtype == torch.uint8


def test_unknown_task_lists_known():
    with pytest.raises(KeyError) as e:
        make_env("FetchNope")
    for t in TASKS:
        assert t in str(e.value)


@pytest.mark.parametrize("n", [0, -1, 2.5, True])
def test_bad_n_envs(n):
    with pytest.raises(ValueError, match="n_envs"):
        make_env("FetchPush", n)


@pytest.mark.parametrize("size", [0, -64])
def test_bad_resolution(size):
    with pytest.raises(ValueError, match="pixel_size"):
        make_env("FetchPush", 1, from_pixels=True, pixel_size=size)


@pytest.mark.parametrize("bad", ["shape", "nan", "inf"])
def test_bad_action_refused_before_simulation(envs, bad):
    env = envs("FetchMovingObstacle", 2)
    td = env.reset()
    before = env.get_state()
    a = torch.zeros(2, 4)
    if bad == "shape":
        a = torch.zeros(2, 3)
    elif bad == "nan":
        a[1, 0] = float("nan")
    else:
        a[0, 2] = float("inf")
    with pytest.raises(ValueError):
        env.step(td.set("action", a))
    after = env.get_state()
    for k in before:
        np.testing.assert_array_equal(before[k], after[k])


def test_observation_layout(envs):
    env = envs("FetchMovingObstacle", 4)
    gen = torch.Generator().manual_seed(0)
    r = run(env, [torch.rand(4, 4, generator=gen) * 2 - 1 for _ in range(10)])
    obs = r["observation"]
    lay = dict(OBSERVATION_LAYOUT)
    assert sum(s.stop - s.start for s in lay.values()) == 25
    torch.testing.assert_close(obs[..., lay["object_pos"]], r["achieved_goal"])
    torch.testing.assert_close(obs[..., lay["object_rel_pos"]], obs[..., lay["object_pos"]] - obs[..., lay["grip_pos"]])
    assert (obs[..., lay["gripper_state"]] == 0).all()
    # velocities equal MuJoCo's own site velocities times the control dt
    d = env._batch.get_data(0)
    v = np.zeros(6)
    mujoco.mj_objectVelocity(env.model, d, mujoco.mjtObj.mjOBJ_SITE, env.ids.grip_site, v, 0)
    np.testing.assert_allclose(obs[0, -1, lay["grip_velp"]].numpy(), v[3:] * env.control_dt, atol=1e-6)
    g = v[3:].copy()
    mujoco.mj_objectVelocity(env.model, d, mujoco.mjtObj.mjOBJ_SITE, env.ids.object_site, v, 0)
    np.testing.assert_allclose(obs[0, -1, lay["object_velp"]].numpy(), (v[3:] - g) * env.control_dt, atol=1e-6)
    np.testing.assert_allclose(obs[0, -1, lay["object_velr"]].numpy(), v[:3] * env.control_dt, atol=1e-6)


@pytest.mark.parametrize("task", TASKS)
def test_horizon_truncates_never_terminates(envs, task):
    env = envs(task, 2)
    T = EXPECTED[task]["T"]
    assert env.horizon == T and env.control_dt == pytest.approx(EXPECTED[task]["dt"])
    r = run(env, [zeros(env)] * T)
    assert not r["terminated"].any()
    assert not r["truncated"][:, :-1].any() and r["truncated"][:, -1].all()
    assert (r["done"] == r["truncated"]).all()


@pytest.mark.parametrize("task", TASKS)
def test_start_goal_obstacle_layout(task):
    spec = EXPECTED[task]
    env = make_env(task, 256, seed=3)
    tds = [env.reset() for _ in range(4)]
    td = tds[-1]
    (sc, sr), (gcs, gr) = spec["start"], spec["goal"]
    start = torch.cat([t["achieved_goal"][:, :2] for t in tds]).double().numpy()
    lo, hi = np.subtract(sc, sr), np.add(sc, sr)
    assert (start >= lo - MM).all() and (start <= hi + MM).all()
    np.testing.assert_allclose(start.min(0), lo, atol=MM)
    np.testing.assert_allclose(start.max(0), hi, atol=MM)
    goal = torch.cat([t["desired_goal"] for t in tds]).double().numpy()
    which = np.argmin([np.abs(goal[:, :2] - c).max(1) for c in gcs], axis=0)
    for i, c in enumerate(gcs):
        g = goal[which == i, :2]
        assert len(g) > 50
        np.testing.assert_allclose(g.min(0), np.subtract(c, gr), atol=MM)
        np.testing.assert_allclose(g.max(0), np.add(c, gr), atol=MM)
    np.testing.assert_allclose(goal[:, 2], env.task.puck_z, atol=1e-9)
    # obstacles: sizes from the model equal the table, static ones where it says, moving ones mid-travel
    boxes = td["obstacle_boxes"].double().numpy()
    assert boxes.shape[1] == len(spec["obstacles"])
    for i, (pos, half, axis, travel, _) in enumerate(spec["obstacles"]):
        np.testing.assert_allclose(env.model.geom_size[env.ids.obstacle_geoms[i]], half, atol=1e-9)
        np.testing.assert_allclose(boxes[:, i, 2:], np.broadcast_to(half[:2], (256, 2)), atol=1e-6)
        for ax in (0, 1):
            expect = 0.5 * (travel[0] + travel[1]) if ax == axis else pos[ax]
            np.testing.assert_allclose(boxes[:, i, ax], expect, atol=MM)
    # the gripper starts at the explicit pose, above the table, behind the puck (farther from the goal)
    grip = td["observation"][:, :3].double().numpy()
    np.testing.assert_allclose(grip, np.broadcast_to(env.task.gripper_start, grip.shape), atol=MM)
    assert (grip[:, 2] > env.task.table_top).all()
    start = td["achieved_goal"][:, :2].double().numpy()
    if task != "FetchPush":
        gc = np.mean(gcs, axis=0)
        assert (np.linalg.norm(grip[:, :2] - gc, axis=1) > np.linalg.norm(start - gc, axis=1)).all()
    else:
        assert (np.linalg.norm(start - grip[:, :2], axis=1) >= 0.1 - 1e-6).all()


@pytest.mark.parametrize("task", OBSTACLE_TASKS)
def test_obstacles_triangle_wave(envs, task):
    env = envs(task, 16)
    spec = EXPECTED[task]
    T = spec["T"]
    r = run(env, [zeros(env)] * T)
    speeds = np.abs(env.obstacle_speed)
    for i, (_, _, axis, travel, grid) in enumerate(spec["obstacles"]):
        if axis is None:
            np.testing.assert_allclose(r["obstacle_boxes"][:, :, i, :2].numpy(), np.broadcast_to(
                r["obstacle_boxes"][:, :1, i, :2].numpy(), r["obstacle_boxes"][:, :, i, :2].shape), atol=1e-7)
            continue
        x = torch.cat([env.reset()["obstacle_boxes"][:, None, i, axis] * 0 + 0.5 * sum(travel),
                       r["obstacle_boxes"][:, :, i, axis]], dim=1).double().numpy()
        assert (x >= travel[0] - 1e-6).all() and (x <= travel[1] + 1e-6).all()
        step = speeds[:, i] * spec["dt"]
        dx = np.diff(x, axis=1)
        # away from the limits every step moves exactly v*dt; the direction flips only at a limit
        near = (np.minimum(x[:, 1:] - travel[0], travel[1] - x[:, 1:]) < step[:, None] + 1e-6) | \
               (np.minimum(x[:, :-1] - travel[0], travel[1] - x[:, :-1]) < step[:, None] + 1e-6)
        np.testing.assert_allclose(np.abs(dx)[~near], np.broadcast_to(step[:, None], dx.shape)[~near], atol=1e-5)
        flips = np.sign(dx[:, 1:]) != np.sign(dx[:, :-1])
        assert flips.any(), "no obstacle reversed within an episode"
        at_limit = (np.minimum(x[:, 1:-1] - travel[0], travel[1] - x[:, 1:-1]) < step[:, None] + 1e-6)
        assert at_limit[flips].all()
        assert np.isin(np.round(speeds[:, i], 9), np.round(grid, 9)).all()


@pytest.mark.parametrize("task", OBSTACLE_TASKS)
def test_speeds_from_grid_and_resampled_every_episode(task):
    env = make_env(task, 16, seed=5)
    grid = EXPECTED[task]["obstacles"][0][4]
    speeds = []
    for _ in range(6):
        env.reset()
        speeds.append(env.obstacle_speed.copy())
    speeds = np.stack(speeds)  # [episodes, envs, obstacles]
    moving = [i for i, o in enumerate(EXPECTED[task]["obstacles"]) if o[2] is not None]
    s = np.abs(speeds[..., moving])
    assert np.isin(np.round(s, 9), np.round(grid, 9)).all()
    assert (speeds[1:, :, moving[0]] != speeds[:-1, :, moving[0]]).mean() > 0.5
    assert len(np.unique(s)) > 3
    assert (np.sign(speeds[..., moving[0]]) > 0).mean() == pytest.approx(0.5, abs=0.2)
    if task == "FetchDoubleObstacle":
        assert (np.sign(speeds[..., 0]) == -np.sign(speeds[..., 1])).all()
        assert (s[..., 0] != s[..., 1]).any()  # drawn independently


def test_success_threshold(envs):
    env = envs("FetchMovingObstacle", 2)
    td = env.reset()
    td = env.step(td.set("action", zeros(env)))["next"]
    ag = td["achieved_goal"]
    # the goal protocol: the step computes reward and success against its input's desired_goal
    td.set("desired_goal", ag + torch.tensor([[0.0485, 0, 0], [0.0515, 0, 0]]))
    td = env.step(td.set("action", zeros(env)))["next"]
    d = (td["achieved_goal"] - td["desired_goal"]).norm(dim=-1)
    assert d[0] < 0.05 < d[1]
    assert td["is_success"].ravel().tolist() == [True, False]
    assert td["reward"].ravel().tolist() == [0.0, -1.0]


def _obstacle_case(env, offsets):
    """Place the puck at obstacle-0 centre + offsets (one row per env) and observe (float64 throughout)."""
    env.reset()
    ob = env.get_state()["mocap_pos"][:, env.ids.obstacle_mocap[0], :2]
    return env.place(object_xy=ob + np.asarray(offsets))


@pytest.mark.parametrize("task", ["FetchMovingObstacle", "FetchDoubleObstacle", "FetchSlideObstacle"])
def test_collision_and_contact_cases(task):
    env = make_env(task, 6, seed=0)
    r = env.object_half[0]
    hx, hy = env.obstacle_half[0]
    offsets = [
        (0.0, hy + r + 0.002),          # 2 mm apart along y: neither
        (0.0, hy + r - 1e-12),          # touching: collision (touching counts) and a MuJoCo contact
        (0.0, hy + r - 0.002),          # 2 mm interpenetration: both
        (hx + r + 0.003, 0.0),          # 3 mm apart along x: neither
        (hx + 0.8 * r, hy + 0.8 * r),   # boxes overlap at a corner, the round puck does not touch: collision only
        (hx + r - 0.002, 0.0),          # 2 mm into the short side: both
    ]
    td = _obstacle_case(env, offsets)
    assert td["collision"].ravel().tolist() == [False, True, True, False, True, True]
    assert td["contact"].ravel().tolist() == [False, True, True, False, False, True]


def test_collision_any_of_several_obstacles():
    env = make_env("FetchMovingCom", 3, seed=0)
    td = env.reset()
    boxes = td["obstacle_boxes"].double().numpy()
    r = env.object_half[0]
    xy = np.stack([boxes[0, 1, :2] + [0, boxes[0, 1, 3] + r - 0.002],   # into the purple wall
                   boxes[1, 2, :2] + [boxes[1, 2, 2] + r - 0.002, 0],   # into the yellow wall
                   [1.30, 0.70]])                                       # free
    td = env.place(object_xy=xy)
    assert td["collision"].ravel().tolist() == [True, True, False]
    assert td["contact"].ravel().tolist() == [True, True, False]


def test_contact_during_steps():
    """A puck left in the moving bar's path gets a MuJoCo contact while stepping."""
    env = make_env("FetchMovingObstacle", 1, seed=0)
    td = env.reset()
    ob = td["obstacle_boxes"][0, 0].double().numpy()
    td = env.place(object_xy=np.array([[1.50, ob[1]]]))  # in the bar's lane, clear of it at step 0
    r = run_from(env, td, 100)
    assert r["contact"].any() and r["collision"].any()
    assert (r["collision"] | ~r["contact"]).all()  # a contact implies box overlap


def run_from(env, td, n):
    out = []
    for _ in range(n):
        td = env.step(td.set("action", zeros(env)))["next"]
        out.append(td.clone())
    return torch.stack(out, 1)


@pytest.mark.parametrize("task", TASKS)
def test_pixels_match_camera_model(task):
    env = make_env(task, 4, seed=2, from_pixels=True)
    td = env.reset()
    px = td["pixels"].numpy().astype(int)
    cam = env.camera
    top = env.task.puck_z + env.task.puck.half_height
    bg_g = 217.0
    for i in range(4):
        img = px[i]
        # red coverage per pixel: anti-aliased edges mix red (255, 0, 0) with the background (112, 217, 143)
        # (on such a mix R = 112 + 143 f and G = 217 (1 - f); purple, blue, yellow and dark side walls fail that)
        f = np.clip((bg_g - img[..., 1]) / bg_g, 0, 1)
        cover = np.where(np.abs(img[..., 0] - (112 + 143 * f)) < 20, f, 0.0)
        cover[cover < 0.05] = 0.0
        assert cover.sum() > 10
        rows, cols = np.mgrid[0:img.shape[0], 0:img.shape[1]]
        centroid = np.array([(cols * cover).sum(), (rows * cover).sum()]) / cover.sum() + 0.5
        expect = cam.world_to_pixel(td["object_box"][i, :2].double().numpy(), z=top)
        assert np.abs(centroid - expect).max() <= 1.0, (centroid, expect)
        # size: pixels mostly covered by the puck (top face or its darker side wall) ~ its projected top face
        h = env.object_half / cam.metres_per_pixel(top)
        area = np.pi * h[0] ** 2 if env.task.puck.shape == "cylinder" else 4 * h[0] * h[1]
        puck_px = (img[..., 0] > img[..., 2] + 20) & (img[..., 1] < bg_g / 2)
        assert puck_px.sum() == pytest.approx(area, rel=0.2)
    # the arm and the table are hidden: only background, puck and obstacle colours remain
    bg = np.array([112, 217, 143])
    assert (np.abs(px - bg).max(-1) <= 2).mean() > 0.5


def test_blue_obstacle_in_pixels():
    env = make_env("FetchMovingObstacle", 1, seed=0, from_pixels=True)
    td = env.reset()
    img = td["pixels"][0].numpy().astype(int)
    blue = (img[..., 2] > 200) & (img[..., 0] < 60) & (img[..., 1] < 60)
    rows, cols = np.nonzero(blue)
    box = td["obstacle_boxes"][0, 0].double().numpy()
    top = env.task.table_top + 2 * 0.025
    expect = env.camera.world_to_pixel(box[:2], z=top)
    assert np.abs(np.array([cols.mean() + 0.5, rows.mean() + 0.5]) - expect).max() <= 1.0
    half_px = box[2:] / env.camera.metres_per_pixel(top)
    assert (cols.max() - cols.min() + 1) == pytest.approx(2 * half_px[0], abs=1.5)
    assert (rows.max() - rows.min() + 1) == pytest.approx(2 * half_px[1], abs=1.5)


def test_partial_reset_leaves_others_untouched():
    env = make_env("FetchDoubleObstacle", 4, seed=0)
    gen = torch.Generator().manual_seed(1)
    td = env.reset()
    for _ in range(7):
        td = env.step(td.set("action", torch.rand(4, 4, generator=gen) * 2 - 1))["next"]
    before = env.get_state()
    mask = torch.tensor([[True], [False], [True], [False]])
    out = env.reset(td.clone().set("_reset", mask))
    after = env.get_state()
    keep = [1, 3]
    for k in before:
        np.testing.assert_array_equal(before[k][keep], after[k][keep])
    assert (after["k"][[0, 2]] == 0).all() and (after["k"][keep] == 7).all()
    for key in ("observation", "achieved_goal", "desired_goal", "obstacle_boxes"):
        torch.testing.assert_close(out[key][keep], td[key][keep])
    np.testing.assert_allclose(out["observation"][[0, 2], :3].numpy(),
                               np.broadcast_to(env.task.gripper_start, (2, 3)), atol=MM)
    # and the untouched envs step on exactly as they would have without the partial reset
    ref = make_env("FetchDoubleObstacle", 4, seed=0)
    gen = torch.Generator().manual_seed(1)
    tr = ref.reset()
    for _ in range(7):
        tr = ref.step(tr.set("action", torch.rand(4, 4, generator=gen) * 2 - 1))["next"]
    a = torch.rand(4, 4, generator=gen) * 2 - 1
    n1 = env.step(out.set("action", a))["next"]
    n2 = ref.step(tr.set("action", a))["next"]
    torch.testing.assert_close(n1["observation"][keep], n2["observation"][keep])


@pytest.mark.parametrize("task", ["FetchMovingCom", "FetchSlideObstacle"])
def test_same_seed_same_rollout(task):
    def roll(seed):
        env = make_env(task, 3)
        env.set_seed(seed)
        gen = torch.Generator().manual_seed(0)
        return run(env, [torch.rand(3, 4, generator=gen) * 2 - 1 for _ in range(20)])

    a, b, c = roll(7), roll(7), roll(8)
    for key in ("observation", "desired_goal", "obstacle_boxes", "contact"):
        assert (a[key] == b[key]).all()
    assert not torch.equal(a["desired_goal"], c["desired_goal"])


def test_collector_yields_whole_episodes():
    from torchrl.collectors import Collector

    env = make_env("FetchPush", 4, seed=0)
    col = Collector(env, None, frames_per_batch=4 * 50, total_frames=4 * 100)
    batches = list(col)
    col.shutdown()
    assert len(batches) == 2
    for b in batches:
        assert b.shape == (4, 50)
        assert b["next", "truncated"][:, -1].all() and not b["next", "truncated"][:, :-1].any()


class _TorchRLTensorDict:
    """The step output built as before the fast path: ``TensorDict(...)`` with its per-value checks."""

    @staticmethod
    def _new_unsafe(source, batch_size, device):
        from tensordict import TensorDict

        return TensorDict(source, batch_size=batch_size, device=device)


@pytest.mark.parametrize("task", task_names())
def test_step_fast_path_gives_the_same_rollout_bit_for_bit(task, monkeypatch):
    """The step's fast path (row-wise cross product, the output TensorDict built without checks) gives every
    tensor of a seeded rollout (across an episode end and reset) equal bit for bit to ``np.cross`` and a checked
    ``TensorDict``."""
    import bbhgg.envs.fetch as fetch

    def rollout():
        env = make_env(task, 3, seed=5)
        torch.manual_seed(0)
        td = env.rollout(env.horizon + 7, auto_reset=True, break_when_any_done=False)
        env.close()
        return td

    fast = rollout()
    monkeypatch.setattr(fetch, "_cross", lambda a, b: np.cross(a, b))
    monkeypatch.setattr(fetch, "TensorDict", _TorchRLTensorDict)
    reference = rollout()
    assert set(fast.keys(True, True)) == set(reference.keys(True, True))
    for key in reference.keys(True, True):
        assert torch.equal(fast[key], reference[key]), key
        assert fast[key].dtype == reference[key].dtype, key
