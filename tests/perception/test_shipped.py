"""The shipped BboxEncoder and slot indices: they load, the recipe's builder finds them, and they see the puck."""
from __future__ import annotations

import json

import pytest
import torch
from torchrl.envs import Compose, TransformedEnv

from bbhgg.envs import make_env
from bbhgg.perception import load_bbox_encoder
from bbhgg.perception.shipped import SHIPPED_ENCODER, SHIPPED_INDEX_DIR, shipped_index
from bbhgg.train.builder import perception_files
from bbhgg.train.config import parse_config
from bbhgg.transforms import BboxEncoderTransform, SlotsToBoxes

TASKS = ["FetchMovingObstacle", "FetchMovingCom", "FetchDoubleObstacle", "FetchSlideObstacle"]


def test_shipped_files_load():
    encoder = load_bbox_encoder(SHIPPED_ENCODER)
    assert sum(p.numel() for p in encoder.parameters()) > 0
    assert SHIPPED_ENCODER.stat().st_size < 5_000_000            # "a few MB"
    for task in TASKS:
        index = json.loads(shipped_index(task).read_text())
        assert index["task"] == task and index["object_slot"] not in index["obstacle_slots"]


def test_builder_defaults_to_the_shipped_files_and_refuses_a_mismatched_pair(tmp_path):
    cfg = parse_config({"task": {"name": "FetchMovingCom"}, "method": {"name": "bbox_hgg", "boxes": "encoder"}})
    assert perception_files(cfg) == (SHIPPED_ENCODER, SHIPPED_INDEX_DIR / "FetchMovingCom.json")
    own = parse_config({"task": {"name": "FetchMovingCom"},
                        "method": {"name": "bbox_hgg", "boxes": "encoder", "encoder": str(tmp_path / "e.pt")}})
    with pytest.raises(ValueError, match="index_dir"):
        perception_files(own)


@pytest.mark.parametrize("task", ["FetchMovingObstacle", "FetchDoubleObstacle"])
def test_shipped_encoder_finds_the_puck(task):
    """On fresh resets, the encoder's puck box is within 2 cm of the simulator's (the benchmark's median: ~7 mm)."""
    base = make_env(task, 8, from_pixels=True, seed=3)
    truth = base.reset()["object_box"][:, :2].clone()
    env = TransformedEnv(make_env(task, 8, from_pixels=True, seed=3),
                         Compose(BboxEncoderTransform(SHIPPED_ENCODER), SlotsToBoxes.from_index_file(shipped_index(task))))
    seen = env.reset()["object_box"][:, :2]
    err = (seen - truth).norm(dim=-1)
    assert float(err.median()) < 0.02, err
    assert torch.isfinite(seen).all()


def test_shipped_encoder_gives_the_same_boxes_in_both_memory_layouts():
    """channels_last (the default) and NCHW convs are the same function: fp32-rounding agreement, any input layout."""
    encoder = load_bbox_encoder(SHIPPED_ENCODER)
    assert encoder.channels_last
    torch.manual_seed(0)
    x = torch.rand(6, 3, 64, 64)
    outs = {}
    for layout in (True, False):
        encoder.channels_last = layout
        for name, inp in (("nchw", x), ("cl", x.contiguous(memory_format=torch.channels_last))):
            with torch.no_grad():
                outs[layout, name] = encoder.posterior(inp)
    ref = outs[False, "nchw"]
    for q in outs.values():
        for key in ref:
            torch.testing.assert_close(q[key], ref[key], rtol=1e-5, atol=1e-5)


def test_shipped_encoder_gives_the_same_outputs_bit_for_bit_at_every_conv_chunk():
    """Without a gradient the convs run ``conv_chunk`` images at a time (for the caches): the same numbers as the
    whole batch at once, for any chunk size, a last chunk shorter than the others included; with a gradient (the
    encoder's training) the batch runs whole, and agrees."""
    encoder = load_bbox_encoder(SHIPPED_ENCODER)
    assert encoder.channels_last and encoder.conv_chunk == 4
    torch.manual_seed(0)
    x = torch.rand(11, 3, 64, 64)
    outs, calls = {}, []
    encoder.convs.register_forward_hook(lambda m, inp, out: calls.append(inp[0].shape[0]))
    for chunk in (None, 1, 3, 4, 11, 20):
        encoder.conv_chunk = chunk
        with torch.no_grad():
            outs[chunk] = encoder.posterior(x)
    assert calls == [11] + [1] * 11 + [3, 3, 3, 2] + [4, 4, 3] + [11, 11]
    for chunk, q in outs.items():
        assert all(torch.equal(q[k], outs[None][k]) for k in q), chunk
    encoder.conv_chunk = 4
    calls.clear()
    with_grad = encoder.posterior(x)
    assert calls == [11]
    assert with_grad["pos_mean"].requires_grad
    for k, v in with_grad.items():
        torch.testing.assert_close(v.detach(), outs[None][k], rtol=1e-6, atol=1e-6)
