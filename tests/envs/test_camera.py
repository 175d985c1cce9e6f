import numpy as np
import pytest
import torch

from bbhgg.envs import TopDownCamera, make_env


@pytest.fixture
def cam():
    return TopDownCamera(pos=(1.3, 0.75, 2.5), fovy=15.0, width=64, height=64, plane_z=0.4)


def test_centre_and_scale(cam):
    np.testing.assert_allclose(cam.world_to_pixel(np.array([1.3, 0.75])), [32.0, 32.0])
    # 2.1 m above the table with fovy 15 deg the view is 2 * 2.1 * tan(7.5 deg) = 0.553 m wide
    assert 2 * cam.half_extent_y() == pytest.approx(0.5529, abs=1e-4)
    # image right = +x, image down = -y
    uv = cam.world_to_pixel(np.array([1.3 + cam.half_extent_x(), 0.75 + cam.half_extent_y()]))
    np.testing.assert_allclose(uv, [64.0, 0.0], atol=1e-9)


def test_round_trips_numpy_and_torch(cam):
    rng = np.random.default_rng(0)
    xy = rng.uniform([1.05, 0.5], [1.55, 1.0], size=(100, 2))
    np.testing.assert_allclose(cam.pixel_to_world(cam.world_to_pixel(xy, z=0.45), z=0.45), xy, atol=1e-12)
    uv = rng.uniform(0, 64, size=(100, 2))
    np.testing.assert_allclose(cam.normalized_to_pixel(cam.pixel_to_normalized(uv)), uv, atol=1e-12)
    boxes = np.concatenate([xy, rng.uniform(0.01, 0.2, size=(100, 2))], axis=1)
    back = cam.normalized_box_to_world(cam.world_box_to_normalized(boxes))
    np.testing.assert_allclose(back, boxes, atol=1e-12)
    t = torch.as_tensor(boxes)
    torch.testing.assert_close(cam.world_box_to_normalized(t), torch.as_tensor(cam.world_box_to_normalized(boxes)))


def test_normalized_units_align_corners(cam):
    # -1 and +1 are the centres of the first and last pixel (affine_grid with align_corners=True)
    np.testing.assert_allclose(cam.normalized_to_pixel(np.array([-1.0, 1.0])), [0.5, 63.5])
    # a half size of 1 normalised unit spans half of (W - 1) pixels
    box = cam.normalized_box_to_world(np.array([0.0, 0.0, 1.0, 1.0]))
    assert box[2] == pytest.approx(31.5 * cam.metres_per_pixel())


@pytest.mark.parametrize("task", ["FetchMovingObstacle", "FetchSlideObstacle"])
def test_env_camera_matches_scene(task):
    env = make_env(task, 1, from_pixels=True, pixel_size=48)
    assert env.camera.width == env.camera.height == 48
    assert env.camera.pos == env.task.camera_pos
    np.testing.assert_allclose(env.model.cam_pos[env.ids.camera], env.task.camera_pos)
    assert env.model.cam_fovy[env.ids.camera] == pytest.approx(15.0)


def _corners_silhouette(cam, centre, half, top, z0):
    """The normalised box around the image points of an upright box's 8 corners (footprint ``centre`` +- ``half``,
    from the plane ``z0`` up to ``z0 + top``): what the camera sees of it."""
    pts = []
    for z in (z0, z0 + top):
        for sx in (-1, 1):
            for sy in (-1, 1):
                pts.append(cam.pixel_to_normalized(cam.world_to_pixel(centre + np.array([sx, sy]) * half, z)))
    pts = np.array(pts)
    lo, hi = pts.min(0), pts.max(0)
    return np.concatenate([(lo + hi) / 2, (hi - lo) / 2])


def test_silhouette_box_to_world_recovers_the_footprint(cam):
    """An upright box's silhouette (its corners' image points) maps back to its footprint, on either side of the
    image centre and across it, in numpy and torch; the plain plane mapping makes it too big on the far side."""
    rng = np.random.default_rng(0)
    z0 = cam.plane_z
    for _ in range(50):
        centre = np.array(cam.pos[:2]) + rng.uniform(-0.3, 0.3, 2)
        half, top = rng.uniform(0.01, 0.2, 2), rng.uniform(0.0, 0.3)
        sil = _corners_silhouette(cam, centre, half, top, z0)
        foot = np.concatenate([centre, half])
        np.testing.assert_allclose(cam.silhouette_box_to_world(sil, top), foot, atol=1e-9)
        torch.testing.assert_close(cam.silhouette_box_to_world(torch.as_tensor(sil), torch.tensor(top, dtype=torch.float64)),
                                   torch.as_tensor(foot), atol=1e-9, rtol=0)
        plain = cam.normalized_box_to_world(sil)
        assert (plain[2:] >= half - 1e-12).all()
        if top > 0.05:
            assert (plain[2:] - half).max() > 1e-3
    np.testing.assert_allclose(cam.silhouette_box_to_world(sil, 0.0), cam.normalized_box_to_world(sil))


def test_silhouette_of_the_rendered_slide_bar():
    """On FetchSlideObstacle's rendered frames the 20 cm bar's blue pixels, mapped with its height, give its
    footprint (the simulator's obstacle box) to within a pixel at the ends that face away from the image centre;
    mapped on the table plane those ends lie up to 2 px beyond it."""
    env = make_env("FetchSlideObstacle", 8, from_pixels=True, seed=3)
    td = env.rollout(30, auto_reset=True, break_when_any_done=False)
    cam, top = env.camera, 2 * env.task.obstacles[0].half[2]
    env.close()
    px = td["next", "pixels"].reshape(-1, cam.height, cam.width, 3).numpy().astype(int)
    sim = td["next", "obstacle_boxes"].reshape(-1, 4).numpy()
    blue = (px[..., 2] > 200) & (px[..., 0] < 60) & (px[..., 1] < 60)
    err_plain, err_top = [], []
    for mask, foot in zip(blue, sim):
        vs, us = np.nonzero(mask)
        lo = cam.pixel_to_normalized(np.array([us.min(), vs.min()], dtype=float))       # pixel edges
        hi = cam.pixel_to_normalized(np.array([us.max() + 1, vs.max() + 1], dtype=float))
        sil = np.concatenate([(lo + hi) / 2, (hi - lo) / 2])
        y_edges = lambda b: np.array([b[1] - b[3], b[1] + b[3]])   # noqa: E731  the bar's long axis: y
        err_plain.append(y_edges(cam.normalized_box_to_world(sil)) - y_edges(foot))
        err_top.append(y_edges(cam.silhouette_box_to_world(sil, top)) - y_edges(foot))
    px_m = cam.metres_per_pixel()
    assert np.abs(err_top).max() / px_m < 1.0
    assert np.abs(err_plain).max() / px_m > 1.5
    assert np.abs(err_top).mean() < 0.6 * np.abs(err_plain).mean()
