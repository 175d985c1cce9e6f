"""The benchmark's ground truth: what the top camera shows of an object (perspective, orientation, picture edge),
and the per-object breakdown and presence counting of ``box_quality``."""
from __future__ import annotations

import mujoco
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from bbhgg.envs import TopDownCamera, make_env
from bbhgg.envs.scene import CAMERA_NAME, PIXEL_GROUPS
from bbhgg.perception.metrics import box_quality, visible_boxes


@pytest.fixture
def cam():
    return TopDownCamera(pos=(0.0, 0.0, 2.0), fovy=30.0, width=64, height=64, plane_z=0.0)


def _px(cam, box):
    """(u0, u1, v0, v1) pixel edges of a normalised box."""
    lo = cam.normalized_to_pixel(box[..., :2] - box[..., 2:])
    hi = cam.normalized_to_pixel(box[..., :2] + box[..., 2:])
    return np.array([lo[0], hi[0], lo[1], hi[1]])


def test_off_axis_box_spans_its_footprint_and_its_nearer_top_face(cam):
    # a box right of and above the image centre: its inner edges are the footprint's, its outer edges the top's
    centre, half = np.array([0.2, 0.1, 0.05]), np.array([0.05, 0.03, 0.05])
    u0, u1, v0, v1 = _px(cam, visible_boxes(cam, centre, half))
    foot_lo = cam.world_to_pixel(np.array([0.15, 0.13]), z=0.0)   # (u, v) of the footprint's left/top corner
    foot_hi = cam.world_to_pixel(np.array([0.25, 0.07]), z=0.0)
    top_lo = cam.world_to_pixel(np.array([0.15, 0.13]), z=0.1)
    top_hi = cam.world_to_pixel(np.array([0.25, 0.07]), z=0.1)
    assert u0 == pytest.approx(foot_lo[0]) and v1 == pytest.approx(foot_hi[1])   # towards the image centre
    assert u1 == pytest.approx(top_hi[0]) and v0 == pytest.approx(top_lo[1])     # away from it: the top face
    assert u1 > foot_hi[0] and v0 < foot_lo[1]


def test_box_wider_than_the_picture_is_cut_at_its_edges(cam):
    wide = visible_boxes(cam, np.array([0.0, 0.0, 0.0]), np.array([5.0, 0.02, 0.0]))
    assert wide[0] == pytest.approx(0.0) and wide[2] == pytest.approx(1 + 1 / 63)   # pixel edges 0 .. 64
    uncut = visible_boxes(cam, np.array([0.0, 0.0, 0.0]), np.array([5.0, 0.02, 0.0]), clip=False)
    assert uncut[2] > 5 and uncut[3] == pytest.approx(wide[3])
    gone = visible_boxes(cam, np.array([9.0, 0.0, 0.0]), np.array([0.1, 0.1, 0.1]))
    assert gone[2] == 0.0


def test_cylinder_upright_and_lying(cam):
    r, h = 0.05, 0.02
    up = visible_boxes(cam, np.array([0.0, 0.0, h]), np.array([r, h]), shape="cylinder")
    # on the axis the top disc (2 h nearer the camera) is what bounds the silhouette
    expect = cam.world_box_to_normalized(np.array([0.0, 0.0, r, r]), z=2 * h)
    np.testing.assert_allclose(up, expect, atol=1e-4)
    lying = visible_boxes(cam, np.array([0.0, 0.0, r]), np.array([r, h]),
                          Rotation.from_euler("x", 90, degrees=True).as_matrix(), shape="cylinder")
    # along y (its axis) it is bounded by its top line, 2 r high; along x by its widest line, r high
    assert lying[3] == pytest.approx(cam.world_box_to_normalized(np.array([0.0, 0.0, r, h]), z=2 * r)[3], rel=1e-9)
    wide = cam.world_box_to_normalized(np.array([0.0, 0.0, r, h]), z=r)[2]
    assert wide < lying[2] < 1.01 * wide
    with pytest.raises(ValueError, match="shape"):
        visible_boxes(cam, np.zeros(3), np.ones(3), shape="sphere")


def _segmentation_extent(env, size=1024):
    """Pixel-edge extents of the puck and the obstacles in a ``size``-pixel segmentation, in 64-px units."""
    m = env.model
    d = mujoco.MjData(m)
    d.qpos[:], d.mocap_pos[:] = env._qpos[0], env._mocap_pos[0]
    mujoco.mj_kinematics(m, d)
    mujoco.mj_camlight(m, d)                   # the camera's pose
    opt = mujoco.MjvOption()
    opt.geomgroup[:] = 0
    for g in PIXEL_GROUPS:
        opt.geomgroup[g] = 1
    r = mujoco.Renderer(m, size, size)
    try:
        r.enable_segmentation_rendering()
        r.update_scene(d, camera=mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_CAMERA, CAMERA_NAME), scene_option=opt)
        seg = r.render()
    finally:
        r.close()
    out = []
    for g in (env.ids.puck_geom, *env.ids.obstacle_geoms):
        rows, cols = np.nonzero((seg[..., 0] == g) & (seg[..., 1] == int(mujoco.mjtObj.mjOBJ_GEOM)))
        out.append(np.array([cols.min(), cols.max() + 1, rows.min(), rows.max() + 1]) * env.camera.width / size)
    return out


@pytest.mark.parametrize("task,tilt", [("FetchMovingCom", 0.0), ("FetchDoubleObstacle", 70.0)])
def test_visible_boxes_match_a_fine_segmentation_render(task, tilt):
    env = make_env(task, 1, from_pixels=True, seed=3, nthread=1)
    try:
        env.reset()
        a = env.ids.puck_qpos
        if tilt:
            w = Rotation.from_euler("xy", [tilt, 20.0], degrees=True).as_quat()   # (x, y, z, w)
            env._qpos[0, a + 3:a + 7] = [w[3], w[0], w[1], w[2]]
            env._qpos[0, a + 2] += 0.03
        seen = _segmentation_extent(env)
        cam, spec = env.camera, env.task
        rot = Rotation.from_quat(np.r_[env._qpos[0, a + 4:a + 7], env._qpos[0, a + 3]]).as_matrix()
        boxes = [visible_boxes(cam, env._qpos[0, a:a + 3], np.asarray(spec.puck.size), rot, shape="cylinder")]
        for j, g in enumerate(env.ids.obstacle_geoms):
            boxes.append(visible_boxes(cam, env._mocap_pos[0, env.ids.obstacle_mocap[j]], env.model.geom_size[g]))
        for box, ref in zip(boxes, seen):
            np.testing.assert_allclose(_px(cam, box), ref, atol=0.05)    # 64-px units; one 1024-px pixel is 1/16
        if task == "FetchMovingCom":   # the 0.6 m purple wall is wider than the picture; the footprint is not cut
            foot = cam.world_box_to_normalized(np.r_[env._mocap_pos[0, env.ids.obstacle_mocap[1], :2],
                                                     env.model.geom_size[env.ids.obstacle_geoms[1]][:2]])
            assert _px(cam, foot)[0] < -2 and seen[2][0] == 0.0
    finally:
        env.close()


def test_box_quality_per_object_bias_and_duplicate_slot_counting():
    px = 31.5
    gt = np.array([[[0.0, 0.0, 0.2, 0.1], [0.5, 0.5, 0.1, 0.1]]] * 3)          # 3 images, 2 objects
    pred = np.zeros((3, 3, 4))
    pred[:, 0] = [1 / px, 0.0, 0.2 + 0.5 / px, 0.1]                          # object 0: +1 px in x, +0.5 px wide
    pred[:, 1] = [0.5, 0.5 - 0.25 / px, 0.1, 0.1]                            # object 1: -0.25 px in y
    pred[:, 2] = [0.5, 0.5, 0.1, 0.1]                                        # a second slot on object 1
    pres = np.array([[1.0, 1.0, 1.0]] * 3)
    q = box_quality(pred, pres, gt, np.ones((3, 2), bool), image_size=64)
    # linear_sum_assignment matches one slot per object: the duplicate is a false positive, never a true one
    assert (q["tp"], q["fp"], q["fn"]) == (6, 3, 0)
    assert q["precision"] == pytest.approx(2 / 3) and q["recall"] == 1.0
    o0, o1 = q["objects"]
    assert (o0["tp"], o0["n"], o1["tp"], o1["n"]) == (3, 3, 3, 3)
    assert o0["dx_px"] == pytest.approx(1.0) and o0["dhx_px"] == pytest.approx(0.5) and o0["dy_px"] == 0.0
    assert o1["dx_px"] == 0.0 and o1["dy_px"] == 0.0    # the closer (duplicate) slot took the match
    pres[:, 2] = 0.1
    q = box_quality(pred, pres, gt, np.ones((3, 2), bool), image_size=64)
    assert q["fp"] == 0 and q["objects"][1]["dy_px"] == pytest.approx(-0.25)
