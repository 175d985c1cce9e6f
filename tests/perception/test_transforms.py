"""BboxEncoderTransform and SlotsToBoxes: keys and specs on a pixel env, reset and step, offline use, bad input."""
from __future__ import annotations

import json

import pytest
import torch
from tensordict import TensorDict
from torchrl.envs import Compose, TransformedEnv
from torchrl.envs.utils import check_env_specs

from bbhgg.envs import TopDownCamera, make_env
from bbhgg.perception import BboxEncoder, BboxEncoderConfig
from bbhgg.perception._io import save_atomic
from bbhgg.transforms import BboxEncoderTransform, CollisionPenaltyReward, ObstacleStateExtension, SlotsToBoxes
from bbhgg.transforms.perception import NOT_VISIBLE_BOX

SMALL = BboxEncoderConfig(channels=(8, 8, 8), hidden=16)


@pytest.fixture(scope="module")
def encoder():
    torch.manual_seed(0)
    return BboxEncoder(SMALL)


def stack(encoder, task="FetchMovingCom", n=2, **kw):
    base = make_env(task, n, from_pixels=True, seed=0, **kw)
    k = base.n_obstacles
    return TransformedEnv(base, Compose(BboxEncoderTransform(encoder), SlotsToBoxes(4, list(range(k))),
                                        ObstacleStateExtension(), CollisionPenaltyReward(eta=-3.0)))


def test_check_env_specs_with_the_full_stack(encoder):
    env = stack(encoder)
    check_env_specs(env, seed=0)
    spec = env.observation_spec
    assert spec["slot_boxes"].shape == (2, 5, 4) and spec["slot_presence"].shape == (2, 5)
    assert spec["obstacle_boxes"].shape == (2, 3, 4) and spec["obstacle_features"].shape == (2, 33)
    env.close()


def test_reset_and_step_write_the_encoders_boxes(encoder):
    env = stack(encoder)
    td = env.reset()
    base = env.base_env
    cam = base.camera
    boxes, pres = encoder.eval().encode_pixels(td["pixels"])
    assert torch.allclose(td["slot_boxes"], boxes) and torch.allclose(td["slot_presence"], pres)
    metres = cam.normalized_box_to_world(boxes)
    assert torch.allclose(td["obstacle_boxes"], metres[:, :3])
    visible = pres[:, 4] > 0.8
    expect_obj = torch.where(visible[:, None], metres[:, 4], torch.tensor(NOT_VISIBLE_BOX))
    assert torch.allclose(td["object_box"], expect_obj)
    # the simulator's boxes are overwritten (they differ from the random encoder's)
    sim = base.reset()
    assert not torch.allclose(td["obstacle_boxes"], sim["obstacle_boxes"])
    td = env.rand_step(td)
    nxt = td["next"]
    boxes, _ = encoder.encode_pixels(nxt["pixels"])
    assert torch.allclose(nxt["slot_boxes"], boxes)
    assert torch.allclose(nxt["obstacle_boxes"], cam.normalized_box_to_world(boxes)[:, :3])
    env.close()


def test_partial_reset_keeps_shapes(encoder):
    env = stack(encoder, n=3)
    td = env.reset()
    td = env.rand_step(td)
    reset = TensorDict({"_reset": torch.tensor([[True], [False], [True]])}, [3])
    out = env.reset(reset)
    assert out["slot_boxes"].shape == (3, 5, 4) and out["obstacle_features"].shape == (3, 33)
    env.close()


def test_offline_forward_on_root_and_next(encoder):
    t = BboxEncoderTransform(encoder)
    pix = torch.randint(0, 256, (4, 6, 64, 64, 3), dtype=torch.uint8)
    td = TensorDict({"pixels": pix, "next": TensorDict({"pixels": pix.flip(0)}, [4, 6])}, [4, 6])
    t(td)
    assert td["slot_boxes"].shape == (4, 6, 5, 4) and td["next", "slot_presence"].shape == (4, 6, 5)
    assert torch.allclose(td["next", "slot_boxes"], td["slot_boxes"].flip(0))
    with pytest.raises(KeyError):
        t(TensorDict({}, []))


def test_slots_to_boxes_by_hand():
    cam = TopDownCamera(pos=(1.3, 0.75, 2.5), fovy=15.0, width=64, height=64, plane_z=0.4)
    t = SlotsToBoxes(object_slot=1, obstacle_slots=[3, 0], camera=cam, collision_key="collision")
    boxes = torch.zeros(2, 5, 4)
    boxes[:, 1] = torch.tensor([0.0, 0.0, 0.1, 0.1])           # puck at the image centre
    boxes[:, 3] = torch.tensor([0.15, 0.0, 0.05, 0.05])        # overlaps it (gap 0.15 < 0.1 + 0.05)
    boxes[:, 0] = torch.tensor([-0.9, 0.9, 0.05, 0.05])        # far: bottom left of the image = low x, low y
    pres = torch.tensor([[1.0, 0.9, 0.0, 1.0, 0.0], [1.0, 0.8, 0.0, 1.0, 0.0]])
    td = t(TensorDict({"slot_boxes": boxes, "slot_presence": pres}, [2]))
    assert torch.allclose(td["object_box"][0, :2], torch.tensor([1.3, 0.75]), atol=1e-5)
    assert td["object_box"][1].tolist() == list(NOT_VISIBLE_BOX)          # presence 0.8 is not > 0.8
    assert torch.allclose(td["obstacle_boxes"], cam.normalized_box_to_world(boxes[:, [3, 0]]))
    far = td["obstacle_boxes"][0, 1]
    assert far[0] < 1.3 and far[1] < 0.75                       # image right = +x, image down = -y
    assert td["collision"].tolist() == [[True], [False]]       # no collision when the puck is not visible
    with pytest.raises(ValueError, match="out of range"):
        SlotsToBoxes(7, [0], camera=cam)(TensorDict({"slot_boxes": boxes, "slot_presence": pres}, [2]))
    with pytest.raises(ValueError, match="distinct"):
        SlotsToBoxes(1, [1, 2], camera=cam)


def test_from_index_file(tmp_path):
    path = tmp_path / "idx.json"
    path.write_text(json.dumps({"object_slot": 2, "obstacle_slots": [0, 4]}))
    t = SlotsToBoxes.from_index_file(path)
    assert t.object_slot == 2 and t.obstacle_slots == [0, 4]
    with pytest.raises(FileNotFoundError, match="index_inference"):
        SlotsToBoxes.from_index_file(tmp_path / "none.json")
    (tmp_path / "bad.json").write_text("{}")
    with pytest.raises(ValueError, match="not an index-inference result"):
        SlotsToBoxes.from_index_file(tmp_path / "bad.json")
    with pytest.raises(RuntimeError, match="needs a camera"):
        t(TensorDict({"slot_boxes": torch.zeros(5, 4), "slot_presence": torch.ones(5)}, []))


def test_bad_inputs(encoder, tmp_path):
    # an env whose pixels are not the encoder's size: caught when the specs are built
    env = TransformedEnv(make_env("FetchMovingObstacle", 1, from_pixels=True, pixel_size=32, seed=0),
                         BboxEncoderTransform(encoder))
    with pytest.raises(ValueError, match="encoder needs uint8"):
        env.observation_spec
    t = BboxEncoderTransform(encoder)
    for bad, match in ((torch.zeros(2, 64, 64, 3), "uint8"), (torch.zeros(2, 64, 64, 4, dtype=torch.uint8), "H, W, 3"),
                       (torch.zeros(2, 32, 32, 3, dtype=torch.uint8), "64 x 64")):
        with pytest.raises(ValueError, match=match):
            t(TensorDict({"pixels": bad}, [2]))
    with pytest.raises(FileNotFoundError):
        BboxEncoderTransform(tmp_path / "missing.pt")
    (tmp_path / "corrupt.pt").write_bytes(b"\x00" * 10)
    with pytest.raises(ValueError, match="not a readable"):
        BboxEncoderTransform(tmp_path / "corrupt.pt")
    path = save_atomic({"config": SMALL.to_dict(), "model": encoder.state_dict()}, tmp_path / "ok.pt")
    assert BboxEncoderTransform(path).slots == 5


def test_slot_groups_give_union_boxes():
    cam = TopDownCamera(pos=(1.3, 0.75, 2.5), fovy=15.0, width=64, height=64, plane_z=0.4)
    t = SlotsToBoxes([2, 4], [[0, 1], 3], camera=cam)
    boxes = torch.zeros(1, 5, 4)
    boxes[0, 2] = torch.tensor([0.0, -0.1, 0.1, 0.1])           # two halves of the puck ...
    boxes[0, 4] = torch.tensor([0.0, 0.1, 0.1, 0.1])
    boxes[0, 0] = torch.tensor([0.5, 0.5, 0.1, 0.05])           # ... and of a bar
    boxes[0, 1] = torch.tensor([0.7, 0.5, 0.1, 0.05])
    boxes[0, 3] = torch.tensor([-0.5, 0.5, 0.1, 0.1])
    pres = torch.tensor([[1.0, 1.0, 0.9, 1.0, 0.3]])
    td = t(TensorDict({"slot_boxes": boxes, "slot_presence": pres}, [1]))
    # the puck: only slot 2 is present, so its box alone; the bar: the union of slots 0 and 1
    assert torch.allclose(td["object_box"], cam.normalized_box_to_world(boxes[:, 2]))
    bar = cam.normalized_box_to_world(torch.tensor([[0.6, 0.5, 0.2, 0.05]]))
    assert torch.allclose(td["obstacle_boxes"][:, 0], bar, atol=1e-6)
    assert td["obstacle_boxes"].shape == (1, 2, 4)
    pres[0, 4] = 0.95                                         # both puck slots present: their union
    td = t(TensorDict({"slot_boxes": boxes, "slot_presence": pres}, [1]))
    assert torch.allclose(td["object_box"], cam.normalized_box_to_world(torch.tensor([[0.0, 0.0, 0.1, 0.2]])),
                          atol=1e-6)
    pres[0, [2, 4]] = 0.1                                     # none present: not visible
    td = t(TensorDict({"slot_boxes": boxes, "slot_presence": pres}, [1]))
    assert td["object_box"][0].tolist() == list(NOT_VISIBLE_BOX)


def test_hold_unseen_keeps_the_last_seen_puck_box():
    """hold_unseen: on env steps an unseen puck keeps its last seen box (and collides with it); a reset starts
    afresh for the envs it resets only; the stateless forward never holds; off by default."""
    cam = TopDownCamera(pos=(1.3, 0.75, 2.5), fovy=15.0, width=64, height=64, plane_z=0.4)
    t = SlotsToBoxes(1, [0], camera=cam, hold_unseen=True)
    boxes = torch.zeros(2, 3, 4)
    boxes[:, 0] = torch.tensor([0.25, 0.0, 0.2, 0.2])           # an obstacle ...
    boxes[:, 1] = torch.tensor([0.0, 0.0, 0.1, 0.1])            # ... overlapping the puck box
    seen, unseen = torch.ones(2, 3), torch.tensor([[1.0, 0.1, 0.0]] * 2)

    def frame(pres, dx=0.0):
        b = boxes.clone()
        b[:, 1, 0] += dx
        return TensorDict({"slot_boxes": b, "slot_presence": pres.clone()}, [2])

    first = t._reset(None, frame(seen))
    assert first["collision"].all()
    box0 = first["object_box"].clone()
    step = t._call(frame(unseen, dx=-0.5))                      # hidden (and the slot's box wanders): held
    assert torch.equal(step["object_box"], box0) and step["collision"].all()
    assert t.forward(frame(unseen))["object_box"].tolist() == [list(NOT_VISIBLE_BOX)] * 2   # stateless: no hold
    moved = t._call(frame(seen, dx=-0.5))                        # seen again: its own box, apart from the bar
    assert not moved["collision"].any() and not torch.equal(moved["object_box"], box0)
    # a partial reset: env 0 starts unseen (nothing to hold), env 1 keeps its last seen box
    reset = t._reset(TensorDict({"_reset": torch.tensor([[True], [False]])}, [2]), frame(unseen))
    assert reset["object_box"][0].tolist() == list(NOT_VISIBLE_BOX) and not reset["collision"][0]
    assert torch.equal(reset["object_box"][1], moved["object_box"][1])
    # without the option an unseen puck is not visible, and never collides
    plain = SlotsToBoxes(1, [0], camera=cam)
    plain._reset(None, frame(seen))
    out = plain._call(frame(unseen))
    assert out["object_box"].tolist() == [list(NOT_VISIBLE_BOX)] * 2 and not out["collision"].any()


def test_keep_object_box_maps_only_the_obstacles():
    """keep_object_box: the tensordict's puck box stays (and collides with the encoder's obstacle boxes, seen or
    not by the encoder), the obstacles come from their slots; a tensordict without the box and the hold are
    refused."""
    cam = TopDownCamera(pos=(1.3, 0.75, 2.5), fovy=15.0, width=64, height=64, plane_z=0.4)
    boxes = torch.zeros(2, 3, 4)
    boxes[:, 0] = torch.tensor([0.25, 0.0, 0.2, 0.2])            # the obstacle's slot
    boxes[:, 1] = torch.tensor([-0.8, 0.8, 0.1, 0.1])            # the puck's slot: far from the obstacle
    bar = cam.normalized_box_to_world(boxes[:1, 0])[0]
    puck = torch.tensor([[float(bar[0]), float(bar[1]), 0.02, 0.02],      # env 0: on the bar
                         [float(bar[0]) + 0.2, float(bar[1]), 0.02, 0.02]])  # env 1: clear of it
    pres = torch.tensor([[1.0, 0.1, 0.0], [1.0, 1.0, 0.0]])      # the encoder misses env 0's puck
    td = TensorDict({"slot_boxes": boxes, "slot_presence": pres, "object_box": puck.clone()}, [2])
    kept = SlotsToBoxes(1, [0], camera=cam, keep_object_box=True)
    for out in (kept(td.clone()), kept._call(td.clone()), kept._reset(None, td.clone())):
        assert torch.equal(out["object_box"], puck)
        torch.testing.assert_close(out["obstacle_boxes"][:, 0], cam.normalized_box_to_world(boxes[:, 0]))
        assert out["collision"].squeeze(-1).tolist() == [True, False]
    plain = SlotsToBoxes(1, [0], camera=cam)(td.clone())          # the default: the puck's slot, unseen in env 0
    assert plain["object_box"][0].tolist() == list(NOT_VISIBLE_BOX) and not plain["collision"].any()
    with pytest.raises(KeyError, match="keep_object_box=True keeps 'object_box'"):
        kept(td.exclude("object_box"))
    with pytest.raises(ValueError, match="keep_object_box does not use it"):
        SlotsToBoxes(1, [0], camera=cam, keep_object_box=True, hold_unseen=True)


def test_keep_object_box_on_a_pixel_env(encoder):
    """On a pixel env the kept puck box is the simulator's (the specs unchanged) and the obstacles the encoder's."""
    def rollout(keep):
        base = make_env("FetchSlideObstacle", 2, from_pixels=True, seed=0)
        env = TransformedEnv(base, Compose(BboxEncoderTransform(encoder),
                                           SlotsToBoxes(4, [0], keep_object_box=keep), ObstacleStateExtension()))
        check_env_specs(env, seed=0)
        torch.manual_seed(0)
        td = env.rollout(6, break_when_any_done=False)
        env.close()
        return td

    sim = make_env("FetchSlideObstacle", 2, from_pixels=True, seed=0)
    check_env_specs(sim, seed=0)                                  # the same env draws as the stacks' checks
    torch.manual_seed(0)
    truth = sim.rollout(6, break_when_any_done=False)
    sim.close()
    kept, plain = rollout(True), rollout(False)
    torch.testing.assert_close(kept["next", "object_box"], truth["next", "object_box"])
    torch.testing.assert_close(kept["next", "obstacle_boxes"], plain["next", "obstacle_boxes"])
    assert not torch.allclose(kept["next", "obstacle_boxes"], truth["next", "obstacle_boxes"])


def test_obstacle_tops_map_silhouettes_to_footprints():
    """obstacle_tops: each box is the footprint of an object of that height whose silhouette the slot holds (the
    camera's silhouette mapping, per slot); a puck beside a tall bar's far side, where the bar's top face spreads
    over it in the image, no longer collides; bad heights are refused."""
    cam = TopDownCamera(pos=(1.3, 0.75, 2.5), fovy=15.0, width=64, height=64, plane_z=0.4)
    boxes = torch.zeros(1, 3, 4, dtype=torch.float64)
    boxes[0, 0] = torch.tensor([0.5, 0.0, 0.3, 0.1])            # a tall bar right of the centre (edges 0.2, 0.8)
    boxes[0, 1] = torch.tensor([0.78, 0.0, 0.02, 0.02])         # the puck beside its far edge, in its top's spread
    td = TensorDict({"slot_boxes": boxes, "slot_presence": torch.ones(1, 3)}, [1])
    plain = SlotsToBoxes(1, [0], camera=cam)(td.clone())
    tall = SlotsToBoxes(1, [0], camera=cam, object_top=0.04, obstacle_tops=[0.2])(td.clone())
    torch.testing.assert_close(tall["obstacle_boxes"][:, 0], cam.silhouette_box_to_world(boxes[:, 0], 0.2))
    torch.testing.assert_close(tall["object_box"], cam.silhouette_box_to_world(boxes[:, 1], 0.04))
    torch.testing.assert_close(plain["obstacle_boxes"][:, 0], cam.normalized_box_to_world(boxes[:, 0]))
    assert plain["collision"].all() and not tall["collision"].any()
    # the bar's near edge stays, its far edge moves in
    near = lambda b: b[..., 0] - b[..., 2]   # noqa: E731
    torch.testing.assert_close(near(tall["obstacle_boxes"]), near(plain["obstacle_boxes"]))
    assert (tall["obstacle_boxes"][..., 2] < plain["obstacle_boxes"][..., 2]).all()
    zero = SlotsToBoxes(1, [0], camera=cam, obstacle_tops=[0.0])(td.clone())
    torch.testing.assert_close(zero["obstacle_boxes"], plain["obstacle_boxes"])
    with pytest.raises(ValueError, match="one height per obstacle"):
        SlotsToBoxes(1, [0, 2], camera=cam, obstacle_tops=[0.2])
    with pytest.raises(ValueError, match="object_top is used with obstacle_tops"):
        SlotsToBoxes(1, [0], camera=cam, object_top=0.04)


def test_hold_unseen_on_a_pixel_env(encoder):
    base = make_env("FetchMovingObstacle", 2, from_pixels=True, seed=0)
    env = TransformedEnv(base, Compose(BboxEncoderTransform(encoder), SlotsToBoxes(4, [0], hold_unseen=True),
                                       ObstacleStateExtension()))
    check_env_specs(env, seed=0)
    td = env.rollout(5, auto_reset=True, break_when_any_done=False)
    assert td["next", "object_box"].shape == (2, 5, 4) and td["next", "collision"].dtype == torch.bool
    env.close()
