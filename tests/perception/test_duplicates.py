"""Duplicate-slot suppression: by hand, properties, batch shapes, and as BboxEncoderTransform's option."""
from __future__ import annotations

import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st
from tensordict import TensorDict
from torchrl.envs import TransformedEnv
from torchrl.envs.utils import check_env_specs

from bbhgg.envs import make_env
from bbhgg.perception import BboxEncoder, BboxEncoderConfig
from bbhgg.perception.duplicates import box_iou_torch, suppress_duplicates
from bbhgg.perception.metrics import box_iou
from bbhgg.transforms import BboxEncoderTransform

SMALL = BboxEncoderConfig(channels=(8, 8, 8), hidden=16)


def test_iou_agrees_with_the_metrics_one():
    g = torch.Generator().manual_seed(0)
    a = torch.cat([torch.rand(50, 2, generator=g) * 2 - 1, torch.rand(50, 2, generator=g) * 0.3], -1).double()
    b = torch.cat([torch.rand(50, 2, generator=g) * 2 - 1, torch.rand(50, 2, generator=g) * 0.3], -1).double()
    assert torch.allclose(box_iou_torch(a, b), torch.from_numpy(box_iou(a.numpy(), b.numpy())))
    assert float(box_iou_torch(torch.zeros(4), torch.zeros(4))) == 0.0          # empty boxes: 0, not NaN


def test_duplicate_pair_keeps_the_more_present():
    boxes = torch.tensor([[0.0, 0.0, 0.1, 0.1], [0.5, 0.5, 0.2, 0.1], [0.01, 0.01, 0.1, 0.1]])
    out = suppress_duplicates(boxes, torch.tensor([0.9, 0.95, 0.97]))
    assert out.tolist() == pytest.approx([0.0, 0.95, 0.97])


def test_absent_slots_are_left_alone_and_do_not_suppress():
    boxes = torch.tensor([[0.0, 0.0, 0.1, 0.1], [0.0, 0.0, 0.1, 0.1]])
    # slot 1 is absent (0.5 <= 0.8): slot 0 keeps its presence, slot 1 keeps its 0.5
    assert suppress_duplicates(boxes, torch.tensor([0.9, 0.5])).tolist() == pytest.approx([0.9, 0.5])


def test_touching_objects_are_not_duplicates():
    # a puck (half 0.05) pressed against a bar (half 0.2 x 0.05): the boxes touch, IoU 0
    boxes = torch.tensor([[0.0, 0.0, 0.05, 0.05], [0.0, 0.1, 0.2, 0.05]])
    assert suppress_duplicates(boxes, torch.tensor([0.99, 0.99])).tolist() == pytest.approx([0.99, 0.99])
    # the puck's box inside the bar's box (overlapping objects): IoU 0.25 < 0.5, both kept
    boxes = torch.tensor([[0.0, 0.0, 0.05, 0.05], [0.0, 0.0, 0.2, 0.05]])
    assert (suppress_duplicates(boxes, torch.tensor([0.99, 0.99])) > 0).all()


def test_greedy_chain():
    # A ~ B, B ~ C, A !~ C with B strongest: B suppresses both; with A strongest, A suppresses B and C survives
    boxes = torch.tensor([[0.0, 0.0, 0.1, 0.1], [0.04, 0.0, 0.1, 0.1], [0.08, 0.0, 0.1, 0.1]])
    assert box_iou_torch(boxes[0], boxes[2]) < 0.5 < box_iou_torch(boxes[0], boxes[1])
    assert suppress_duplicates(boxes, torch.tensor([0.9, 0.99, 0.95])).tolist() == pytest.approx([0.0, 0.99, 0.0])
    assert suppress_duplicates(boxes, torch.tensor([0.99, 0.9, 0.95])).tolist() == pytest.approx([0.99, 0.0, 0.95])


def test_batched_equals_one_by_one():
    g = torch.Generator().manual_seed(1)
    boxes = torch.cat([torch.rand(3, 4, 5, 2, generator=g) * 0.4 - 0.2, torch.rand(3, 4, 5, 2, generator=g) * 0.2 + 0.05], -1)
    pres = torch.rand(3, 4, 5, generator=g)
    out = suppress_duplicates(boxes, pres)
    assert out.shape == pres.shape
    for i in range(3):
        for j in range(4):
            assert torch.equal(out[i, j], suppress_duplicates(boxes[i, j], pres[i, j]))


def test_bad_shapes():
    with pytest.raises(ValueError, match="boxes"):
        suppress_duplicates(torch.zeros(2, 5, 4), torch.zeros(2, 4))


box = st.tuples(st.floats(-1, 1), st.floats(-1, 1), st.floats(0.01, 0.3), st.floats(0.01, 0.3))


@settings(max_examples=100, deadline=None)
@given(st.lists(box, min_size=1, max_size=6), st.lists(st.floats(0, 1), min_size=6, max_size=6))
def test_properties(boxes, pres):
    """No two kept present slots overlap beyond the threshold; every suppressed slot overlaps a kept, more present one;
    a present slot is never created."""
    boxes = torch.tensor(boxes, dtype=torch.float64)
    pres = torch.tensor(pres[: len(boxes)], dtype=torch.float64)
    out = suppress_duplicates(boxes, pres)
    kept = out > 0.8
    iou = box_iou_torch(boxes[:, None], boxes[None])
    assert not (kept[:, None] & kept[None] & (iou > 0.5) & ~torch.eye(len(boxes), dtype=torch.bool)).any()
    assert (kept <= (pres > 0.8)).all()
    for s in torch.nonzero((pres > 0.8) & ~kept).flatten():
        assert (kept & (iou[s] > 0.5) & (pres >= pres[s])).any()


def test_transform_option_on_an_env():
    torch.manual_seed(0)
    enc = BboxEncoder(SMALL)
    env = TransformedEnv(make_env("FetchMovingObstacle", 2, from_pixels=True, seed=0),
                         BboxEncoderTransform(enc, suppress_iou=0.5))
    check_env_specs(env, seed=0)
    td = env.rollout(3)
    raw = BboxEncoderTransform(enc).encode(td["pixels"])          # one batch of 6 frames (the env: 3 of 2)
    assert torch.allclose(td["slot_boxes"], raw[0], atol=1e-5)
    assert torch.allclose(td["slot_presence"], suppress_duplicates(raw[0], raw[1]), atol=1e-5)
    env.close()
    with pytest.raises(ValueError, match="suppress_iou"):
        BboxEncoderTransform(enc, suppress_iou=1.5)


def test_transform_option_offline():
    torch.manual_seed(0)
    enc = BboxEncoder(SMALL)
    pixels = torch.randint(0, 255, (4, 64, 64, 3), dtype=torch.uint8)
    td = TensorDict({"pixels": pixels, "next": {"pixels": pixels}}, [4])
    BboxEncoderTransform(enc, suppress_iou=0.0)(td)
    b, p = td["next", "slot_boxes"], td["next", "slot_presence"]
    assert torch.equal(p, suppress_duplicates(b, BboxEncoderTransform(enc).encode(pixels)[1], iou_threshold=0.0))
