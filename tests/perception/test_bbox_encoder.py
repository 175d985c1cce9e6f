"""BboxEncoder: the spatial transformer's cut and paste, inference conventions, the loss on a tiny dataset, loading."""
from __future__ import annotations

import numpy as np
import pytest
import torch

from bbhgg.perception import BboxEncoder, BboxEncoderConfig, generate_dataset, load_bbox_encoder
from bbhgg.perception._io import save_atomic
from bbhgg.perception.bbox_encoder import crop, paste, pixels_to_input
from bbhgg.perception.monet import images_to_float

TINY = BboxEncoderConfig(image_size=32, channels=(8, 8, 8), hidden=32, glimpse=16)


def _pixel_box(c0, c1, r0, r1, size):
    """Normalised (align_corners) box spanning pixel centres columns c0..c1, rows r0..r1."""
    u = lambda i: i / (size - 1) * 2 - 1  # noqa: E731
    return torch.tensor([[(u(c0) + u(c1)) / 2, (u(r0) + u(r1)) / 2, (u(c1) - u(c0)) / 2, (u(r1) - u(r0)) / 2]])


def test_cut_then_paste_reproduces_the_box_region():
    torch.manual_seed(0)
    img = torch.rand(1, 3, 20, 20)
    box = _pixel_box(4, 12, 7, 15, 20)                       # columns 4..12, rows 7..15: 9 x 9 pixels
    glimpse = crop(img, box, 9)                              # one sample per pixel: the glimpse is the region
    assert glimpse.shape == (1, 3, 9, 9)
    assert torch.allclose(glimpse, img[:, :, 7:16, 4:13], atol=1e-5)
    back = paste(glimpse, box, 20, 20)
    inside = torch.zeros(20, 20, dtype=torch.bool)
    inside[7:16, 4:13] = True
    assert torch.allclose(back[0][:, inside], img[0][:, inside], atol=1e-5)
    assert back[0][:, ~inside].abs().max() < 1e-6
    # a non-square box: x right (columns), y down (rows)
    wide = _pixel_box(2, 17, 3, 6, 20)
    back = paste(crop(img, wide, 16), wide, 20, 20)
    inside = torch.zeros(20, 20, dtype=torch.bool)
    inside[3:7, 2:18] = True
    assert torch.allclose(back[0][:, inside], img[0][:, inside], atol=1e-4)
    assert back[0][:, ~inside].abs().max() < 1e-6


@pytest.mark.parametrize("box", [(0.13, -0.31, 0.27, 0.18), (-0.6, 0.4, 0.05, 0.3)])
def test_cut_then_paste_of_a_smooth_image_with_a_fine_glimpse(box):
    """Any box: inside, the round trip is the image (bilinear of a linear image is exact); outside, zero."""
    size = 48
    lin = torch.linspace(-1, 1, size)
    yy, xx = torch.meshgrid(lin, lin, indexing="ij")
    img = torch.stack([xx, yy, xx * 0 + 1])[None]            # linear in x and y
    b = torch.tensor([box])
    back = paste(crop(img, b, 64), b, size, size)
    px, py, sx, sy = box
    inside = ((xx - px).abs() <= sx * 0.98) & ((yy - py).abs() <= sy * 0.98)
    outside = ((xx - px).abs() > sx * 1.1) | ((yy - py).abs() > sy * 1.1)
    assert inside.sum() > 10
    assert torch.allclose(back[0][:, inside], img[0][:, inside], atol=1e-4)
    assert back[0][:, outside].abs().max() < 1e-6


def test_paste_of_ones_is_the_box_indicator():
    box = _pixel_box(2, 5, 1, 3, 8)
    ind = paste(torch.ones(1, 1, 4, 4), box, 8, 8)[0, 0]
    expect = torch.zeros(8, 8)
    expect[1:4, 2:6] = 1
    assert torch.allclose(ind, expect, atol=1e-5)


def test_encode_conventions():
    torch.manual_seed(0)
    enc = BboxEncoder(TINY).eval()
    x = torch.rand(3, 3, 32, 32)
    q = enc.posterior(x)
    boxes, pres = enc.encode(x)
    assert boxes.shape == (3, 5, 4) and pres.shape == (3, 5)
    assert torch.allclose(boxes[..., :2], torch.tanh(q["pos_mean"]))
    assert torch.allclose(boxes[..., 2:], torch.sigmoid(q["dim_mean"]))
    assert torch.allclose(pres, torch.sigmoid(q["pres_logit"]))
    assert q["pres_logit"].abs().max() <= 8.8
    pix = (x.permute(0, 2, 3, 1) * 255).round().to(torch.uint8)
    b2, p2 = enc.encode_pixels(pix.reshape(3, 1, 32, 32, 3))
    assert b2.shape == (3, 1, 5, 4) and p2.shape == (3, 1, 5)
    # the per-slot blocks are independent: changing slot 0's first-layer weights leaves the other slots alone
    with torch.no_grad():
        enc.convs[0].weight[:8] += 1.0
    b3, _ = enc.encode(x)
    assert torch.allclose(b3[:, 1:], boxes[:, 1:]) and not torch.allclose(b3[:, 0], boxes[:, 0])


@pytest.mark.parametrize("bad,match", [
    (torch.zeros(2, 32, 32, 3), "uint8"),
    (torch.zeros(2, 32, 32, 4, dtype=torch.uint8), r"\[..., H, W, 3\]"),
    (torch.zeros(2, 3, 32, 32, dtype=torch.uint8), r"\[..., H, W, 3\]"),
    (torch.zeros(2, 16, 16, 3, dtype=torch.uint8), "32 x 32"),
    (np.zeros((2, 32, 32, 3), np.uint8), "torch.Tensor"),
])
def test_bad_pixels_raise(bad, match):
    with pytest.raises(ValueError, match=match):
        pixels_to_input(bad, 32)


@pytest.fixture(scope="module")
def tiny_data(tmp_path_factory):
    ds = generate_dataset(tmp_path_factory.mktemp("ds32b"), 32, seed=9, size=32, progress=False)
    x = images_to_float(torch.from_numpy(np.array(ds.images)))
    # MONet-like masks from the segmentation (a stand-in target for the loss test): slot 1 + colour
    seg, colour = torch.from_numpy(np.asarray(ds.masks)).long(), np.asarray(ds.colour)
    masks = torch.zeros(len(x), 6, 32, 32)
    masks[:, 0] = (seg == 0).float()
    for i in range(len(x)):
        for k in range(4):
            if colour[i, k] >= 0:
                masks[i, 1 + colour[i, k]] = (seg[i] == k + 1).float()
    return x, masks


@pytest.mark.parametrize("step,pc", [(0, None), (10, 5)])
def test_loss_finite_and_decreasing_on_a_tiny_dataset(tiny_data, step, pc):
    torch.set_num_threads(1)
    torch.manual_seed(0)
    x, masks = tiny_data
    enc = BboxEncoder(TINY)
    opt = torch.optim.Adam(enc.parameters(), lr=2e-3)
    losses = []
    for i in range(30):
        out = enc.loss(x, masks, step + i, bg_start=step, pc_start=pc)
        assert all(torch.isfinite(out[k]) for k in ("loss", "fg", "bg", "kl", "pc"))
        if pc is not None:
            assert out["pc"] >= 0 and out["bg"] != 0
        opt.zero_grad()
        out["loss"].backward()
        opt.step()
        losses.append(float(out["loss"].detach()))
    assert np.mean(losses[-5:]) < np.mean(losses[:5])


def test_loss_rejects_masks_of_the_wrong_shape(tiny_data):
    x, masks = tiny_data
    with pytest.raises(ValueError, match="masks must be"):
        BboxEncoder(TINY).loss(x, masks[:, :5], 0)


def test_checkpoint_round_trip_and_errors(tmp_path):
    enc = BboxEncoder(TINY)
    path = save_atomic({"config": TINY.to_dict(), "model": enc.state_dict()}, tmp_path / "bbox.pt")
    x = torch.rand(2, 3, 32, 32)
    assert torch.allclose(load_bbox_encoder(path).encode(x)[0], enc.eval().encode(x)[0])
    with pytest.raises(FileNotFoundError, match="train_bbox_encoder"):
        load_bbox_encoder(tmp_path / "missing.pt")
    (tmp_path / "corrupt.pt").write_bytes(b"not a checkpoint")
    with pytest.raises(ValueError, match="not a readable BboxEncoder checkpoint"):
        load_bbox_encoder(tmp_path / "corrupt.pt")
    save_atomic({"config": {**TINY.to_dict(), "hidden": 7}, "model": enc.state_dict()}, tmp_path / "other.pt")
    with pytest.raises(ValueError, match="known layout"):
        load_bbox_encoder(tmp_path / "other.pt")
