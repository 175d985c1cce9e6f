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
