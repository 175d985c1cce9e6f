"""The edge fix (the perception log: `git show 2916dcd:docs/perception.md`): the BboxEncoder's ``input_pad`` and the dataset's edge
option, on tiny data. Old checkpoints (no ``input_pad`` in their config) load and behave as before."""
from __future__ import annotations

import dataclasses
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
import torch.nn.functional as F
import yaml

from bbhgg.perception import BboxEncoder, BboxEncoderConfig, MONet, MONetConfig, generate_dataset, load_bbox_encoder
from bbhgg.perception._io import save_atomic
from bbhgg.perception.dataset import ObjectSceneRenderer, mask_boxes, picture_half, sample_scene
from bbhgg.perception.monet import images_to_float
from bbhgg.perception.shipped import SHIPPED_ENCODER

ROOT = Path(__file__).resolve().parents[2]
SMALL64 = dict(image_size=64, channels=(8, 8, 8), hidden=16, glimpse=16)
EDGE = dict(edge_fraction=0.5, rect_max_half_length=0.28)


@pytest.fixture(autouse=True)
def _one_thread():
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)


# ------------------------------------------------------------------------------------------- the encoder
def _reference_encode(enc: BboxEncoder, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """The encoder's deterministic forward written out as it was before ``input_pad`` (valid convs, no pad)."""
    h = x
    for conv in (enc.convs[0], enc.convs[2], enc.convs[4]):
        h = F.relu(F.conv2d(h, conv.weight, conv.bias, stride=2, groups=conv.groups))
    h = h.reshape(x.shape[0], enc.cfg.slots, -1)
    pos, dim = enc.pos_head(h), enc.dim_head(h)
    pres = torch.sigmoid(8.8 * torch.tanh(enc.pres_head(h).squeeze(-1)))
    return torch.cat([torch.tanh(pos[..., :2]), torch.sigmoid(dim[..., :2])], -1), pres


@pytest.mark.parametrize("pad", [0, 4, 5])
def test_padding_keeps_the_output_shapes(pad):
    torch.manual_seed(0)
    enc = BboxEncoder(BboxEncoderConfig(**SMALL64, input_pad=pad)).eval()
    boxes, pres = enc.encode(torch.rand(3, 3, 64, 64))
    assert boxes.shape == (3, 5, 4) and pres.shape == (3, 5)
    assert bool(((pres > 0) & (pres < 1)).all() and (boxes[..., 2:] > 0).all())
    b2, p2 = enc.encode_pixels(torch.randint(0, 256, (2, 4, 64, 64, 3), dtype=torch.uint8))
    assert b2.shape == (2, 4, 5, 4) and p2.shape == (2, 4, 5)
    # the conv weights do not depend on the padding; only the heads' input width does (7 x 7 or 8 x 8 features)
    plain = BboxEncoder(BboxEncoderConfig(**SMALL64))
    for name, p in enc.convs.state_dict().items():
        assert p.shape == plain.convs.state_dict()[name].shape
    assert enc.pos_head[0].in_features == 8 * (7 if pad == 0 else 8) ** 2


def test_only_a_padded_encoder_sees_the_last_row_and_column():
    """Cause (b) of the purple-wall miss: the unpadded valid convs never read row or column 63."""
    torch.manual_seed(1)
    x = torch.rand(2, 3, 64, 64)
    for pad, sees in ((0, False), (4, True)):
        enc = BboxEncoder(BboxEncoderConfig(**SMALL64, input_pad=pad)).eval()
        with torch.no_grad():
            q = enc.posterior(x)
            for idx in ((slice(None), slice(None), 63), (slice(None), slice(None), slice(None), 63),
                        (slice(None), slice(None), 0), (slice(None), slice(None), slice(None), 0)):
                y = x.clone()
                y[idx] = 1.0 - y[idx]
                changed = not torch.equal(enc.posterior(y)["pos_mean"], q["pos_mean"])
                edge_63 = 63 in [i for i in idx if isinstance(i, int)]
                assert changed == (sees or not edge_63), (pad, idx)
    assert BboxEncoderConfig(**SMALL64).unseen_rows() == [63]
    assert BboxEncoderConfig(**SMALL64, input_pad=4).unseen_rows() == []


@pytest.mark.parametrize("pad", [1, 2, 3])
def test_a_padding_that_still_misses_rows_is_refused(pad):
    with pytest.raises(ValueError, match="smallest padding that sees all of them is 4"):
        BboxEncoderConfig(input_pad=pad)
    with pytest.raises(ValueError, match="non-negative"):
        BboxEncoderConfig(input_pad=-1)


def test_config_round_trips_and_old_layouts_keep_their_dict(tmp_path):
    old = BboxEncoderConfig()
    assert "input_pad" not in old.to_dict()                      # resume fingerprints of earlier runs unchanged
    assert BboxEncoderConfig.from_dict(old.to_dict()) == old
    padded = BboxEncoderConfig(**SMALL64, input_pad=4)
    assert padded.to_dict()["input_pad"] == 4 and BboxEncoderConfig.from_dict(padded.to_dict()) == padded
    # the recipe's yaml (which names input_pad: 0) gives the dict of an unpadded encoder, and with the shipped
    # encoder's overrides (PROVENANCE.md: model.input_pad=4, then the fine-tune's model.bg_weight=0.6) its very dict
    model = yaml.safe_load((ROOT / "recipes/conf/perception/bbox_encoder.yaml").read_text())["model"]
    assert model["input_pad"] == 0 and "input_pad" not in BboxEncoderConfig.from_dict(model).to_dict()
    shipped = torch.load(SHIPPED_ENCODER, map_location="cpu", weights_only=True)["config"]
    assert BboxEncoderConfig.from_dict({**model, "input_pad": 4, "bg_weight": 0.6}).to_dict() == shipped
    # a padded checkpoint saved as the recipe saves it loads padded
    torch.manual_seed(2)
    enc = BboxEncoder(padded)
    path = save_atomic({"config": padded.to_dict(), "model": enc.state_dict()}, tmp_path / "pad.pt")
    back = load_bbox_encoder(path)
    assert back.cfg.input_pad == 4
    x = torch.rand(2, 3, 64, 64)
    with torch.no_grad():
        assert torch.equal(back.encode(x)[0], enc.eval().encode(x)[0])
    # a padded config over unpadded weights (or the reverse) is a layout error, not a silent misload
    save_atomic({"config": padded.to_dict(), "model": BboxEncoder(BboxEncoderConfig(**SMALL64)).state_dict()},
                tmp_path / "mixed.pt")
    with pytest.raises(ValueError, match="known layout"):
        load_bbox_encoder(tmp_path / "mixed.pt")


def test_old_checkpoints_load_and_behave_unchanged(tmp_path):
    # a checkpoint written before the field existed (its config has no input_pad)
    torch.manual_seed(3)
    enc = BboxEncoder(BboxEncoderConfig(**SMALL64))
    cfg = BboxEncoderConfig(**SMALL64).to_dict()
    assert "input_pad" not in cfg
    back = load_bbox_encoder(save_atomic({"config": cfg, "model": enc.state_dict()}, tmp_path / "old.pt"))
    assert back.cfg.input_pad == 0
    # its output is exactly the unpadded forward
    x = torch.rand(4, 3, 64, 64, generator=torch.Generator().manual_seed(0))
    with torch.no_grad():
        boxes, pres = back.encode(x)
        ref_boxes, ref_pres = _reference_encode(back, x)
    assert torch.allclose(boxes, ref_boxes, atol=1e-6) and torch.allclose(pres, ref_pres, atol=1e-6)
    # the shipped encoder (padded since 2026-12-15): config as stored, output the forward of the replicate-padded image
    shipped = load_bbox_encoder(SHIPPED_ENCODER)
    assert shipped.cfg.input_pad == 4
    assert shipped.cfg.to_dict() == torch.load(SHIPPED_ENCODER, map_location="cpu", weights_only=True)["config"]
    with torch.no_grad():
        boxes, pres = shipped.encode(x)
        ref_boxes, ref_pres = _reference_encode(shipped, F.pad(x, (4, 4, 4, 4), mode="replicate"))
    assert torch.allclose(boxes, ref_boxes, atol=1e-6) and torch.allclose(pres, ref_pres, atol=1e-6)


# ------------------------------------------------------------------------------------------- the dataset
def test_defaults_draw_exactly_the_table_i_layouts():
    for i in range(200):
        a = sample_scene(np.random.default_rng([0, i]))
        b = sample_scene(np.random.default_rng([0, i]), edge_fraction=0.0, rect_max_half_length=0.25)
        assert a == b and a.edge == [-1] * len(a.slots)


@pytest.fixture(scope="module")
def edge_ds(tmp_path_factory):
    folder = tmp_path_factory.mktemp("edge")
    return generate_dataset(folder, 48, seed=4, size=64, chunk=16, progress=False, **EDGE), folder


def _scenes(n, seed=4):
    return [sample_scene(np.random.default_rng([seed, i]), **EDGE) for i in range(n)]


def _gap(mask: np.ndarray, value: int, side: int) -> int:
    """Pixels between an object's pixels and picture edge ``side`` (-x / +x: the left / right columns; -y / +y:
    the bottom / top rows, image rows run down)."""
    rows, cols = np.nonzero(mask == value)
    assert len(rows) > 0, "an edge object must stay (partly) in view"
    return int({0: cols.min(), 1: mask.shape[1] - 1 - cols.max(), 2: mask.shape[0] - 1 - rows.max(),
                3: rows.min()}[side])


def test_edge_objects_touch_or_cross_the_edge(edge_ds):
    ds, folder = edge_ds
    meta = json.loads((folder / "progress.json").read_text())
    assert meta == {"n": 48, "seed": 4, "size": 64, "done": 48, **EDGE}
    renderer = ObjectSceneRenderer(64)
    gaps, alone, beyond, long_rects, shapes = [], [], 0, 0, set()
    try:
        for i, scene in enumerate(_scenes(len(ds))):
            assert len(scene.edge) == len(scene.slots)
            for k, side in enumerate(scene.edge):
                if scene.shapes[k] == 0 and max(scene.size[k][:2]) > 0.25:
                    long_rects += 1
                if side < 0:
                    continue
                shapes.add(scene.shapes[k])
                # in the scene (another rectangle may cover part of it) and rendered on its own
                gaps.append(_gap(ds.masks[i], k + 1, side))
                one = dataclasses.replace(scene, **{f: [getattr(scene, f)[k]] for f in
                                                    ("slots", "shapes", "colours", "pos", "quat", "size", "edge")})
                alone.append(_gap(renderer.render(one)[1], 1, side))
                if gaps[-1] == 0:                          # its GT box ends exactly at the picture border
                    axis, end = {0: (0, -1.0), 1: (0, 1.0), 2: (1, 1.0), 3: (1, -1.0)}[side]
                    assert abs(ds.boxes[i, k, axis] + end * ds.boxes[i, k, 2 + axis] - end) < 1e-6
                if scene.shapes[k] == 0:                   # a rectangle: is its top face's outer edge beyond it?
                    axis, sign = side // 2, (1.0 if side % 2 else -1.0)
                    outer = sign * (scene.pos[k][axis] - (1.3, 0.75)[axis]) + scene.size[k][axis]
                    beyond += outer > picture_half(scene.pos[k][2] + scene.size[k][2]) + 0.008
    finally:
        renderer.close()
    assert len(gaps) >= 20 and shapes == {0, 1, 2}
    assert max(alone) <= 1                                  # every edge object touches (<= 1 px) or crosses it
    assert np.mean(np.array(gaps) == 0) >= 0.7              # most reach the border pixel in the scene too
    assert beyond >= 5                                      # crossing the edge by more than a pixel
    assert long_rects >= 1


def test_edge_ground_truth_agrees_with_the_rendered_segmentation(edge_ds):
    """Boxes and presence of the saved 64-px dataset against its own masks and a 4x finer render of each scene."""
    ds, _ = edge_ds
    fine = ObjectSceneRenderer(256)
    offsets, border = [], 0
    try:
        for i, scene in enumerate(_scenes(len(ds))):
            boxes, present = mask_boxes(ds.masks[i])
            np.testing.assert_allclose(ds.boxes[i], boxes, atol=1e-6)
            np.testing.assert_array_equal(ds.present[i], present)
            assert not ds.present[i, len(scene.slots):].any()
            _, fine_mask = fine.render(scene)
            fine_boxes, fine_present = mask_boxes(fine_mask)
            for k in range(len(scene.slots)):
                if not present[k]:
                    assert (fine_mask == k + 1).sum() < 64              # at most a sliver the coarse pixels miss
                    continue
                assert fine_present[k]
                for sign in (-1, 1):
                    edge, fine_edge = boxes[k, :2] + sign * boxes[k, 2:], fine_boxes[k, :2] + sign * fine_boxes[k, 2:]
                    assert np.all(np.abs(edge) <= 1 + 1e-6)             # cut at the picture border, never beyond
                    # a box spans its outermost pixel centres, each less than a pixel inside the object's true edge
                    # or the picture's: in coarse pixels (align_corners: u * (n - 1) / n in picture units)
                    offsets += list(sign * (edge * 63 / 64 - fine_edge * 255 / 256) * 32)
                    at_border = np.abs(fine_edge) >= 1 - 1e-6           # the object reaches the picture's edge ...
                    border += int(at_border.sum())
                    assert np.all(np.abs(edge[at_border]) >= 1 - 2 / 63 - 1e-6)   # ... so its GT box does (1 px)
    finally:
        fine.close()
    offsets = np.array(offsets)
    assert border >= 20
    assert np.mean((offsets > -1.25) & (offsets < 0.25)) >= 0.95, np.percentile(offsets, [0, 5, 50, 95, 100])


def test_edge_folder_fingerprint(edge_ds, tmp_path):
    _, folder = edge_ds
    with pytest.raises(ValueError, match="holds a dataset of"):
        generate_dataset(folder, 48, seed=4, size=64, progress=False)           # Table I options on an edge folder
    with pytest.raises(ValueError, match="holds a dataset of"):
        generate_dataset(folder, 48, seed=4, size=64, progress=False, edge_fraction=0.3, rect_max_half_length=0.28)
    table = generate_dataset(tmp_path / "t1", 4, seed=4, size=32, progress=False)
    assert table.meta == {"n": 4, "seed": 4, "size": 32, "done": 4}           # Table I keeps its fingerprint
    with pytest.raises(ValueError, match="edge_fraction"):
        generate_dataset(tmp_path / "bad", 4, edge_fraction=1.5)


# ------------------------------------------------------------------------------------------- training
def test_a_few_padded_training_steps_are_finite_and_fall(edge_ds):
    ds, _ = edge_ds
    torch.manual_seed(5)
    x = images_to_float(torch.from_numpy(np.array(ds.images[:8])))
    seg = torch.from_numpy(np.array(ds.masks[:8])).long()          # stand-in for MONet's masks
    masks = F.one_hot(seg, 6).permute(0, 3, 1, 2).float()
    enc = BboxEncoder(BboxEncoderConfig(**SMALL64, input_pad=4))
    opt = torch.optim.Adam(enc.parameters(), lr=3e-3)

    def fixed_noise_loss() -> float:                   # the same sampling noise before and after: no luck
        state = torch.get_rng_state()
        torch.manual_seed(123)
        with torch.no_grad():
            value = float(enc.loss(x, masks, 0)["loss"])
        torch.set_rng_state(state)
        return value

    before = fixed_noise_loss()
    for step in range(15):
        terms = enc.loss(x, masks, step, bg_start=0, pc_start=10)
        assert all(bool(torch.isfinite(v)) for v in terms.values()), terms
        assert float(terms["pc"]) >= 0 and (step >= 10 or float(terms["pc"]) == 0)
        opt.zero_grad()
        terms["loss"].backward()
        assert all(bool(torch.isfinite(p.grad).all()) for p in enc.parameters())
        opt.step()
    after = fixed_noise_loss()
    assert np.isfinite(after) and after < before - 500, (before, after)


def _run(script: str, *overrides: str) -> subprocess.CompletedProcess:
    env = {**os.environ, "MUJOCO_GL": "egl", "LP_NUM_THREADS": "0", "PYTHONWARNINGS": "ignore",
           "OMP_NUM_THREADS": "1"}
    return subprocess.run([sys.executable, str(ROOT / "recipes" / script), *overrides], capture_output=True,
                          text=True, env=env, cwd=ROOT, timeout=240)


@pytest.mark.slow
def test_recipe_trains_a_padded_encoder_on_another_dataset(edge_ds, tmp_path):
    _, folder = edge_ds
    torch.manual_seed(6)
    monet_cfg = MONetConfig(image_size=64, attention_channels=(8, 16), encoder_channels=(8, 8, 8),
                            encoder_hidden=16, decoder_channels=8)
    monet = save_atomic({"config": monet_cfg.to_dict(), "model": MONet(monet_cfg).state_dict()}, tmp_path / "m.pt")
    out = tmp_path / "bbox_edge"
    common = [f"monet={monet}", f"out={out}", "n_images=24", "holdout=8", "eval_images=8", "batch_size=4",
              "log_every=2", "eval_every=2", "ckpt_every=2", "bg_start=1", "pc_start=2", "model.channels=[8,8,8]",
              "model.hidden=16", "model.glimpse=16"]
    r = _run("train_bbox_encoder.py", f"dataset={folder}", "model.input_pad=4", "steps=3", *common)
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-2000:]
    saved = torch.load(out / "bbox_encoder.pt", weights_only=True)
    assert saved["config"]["input_pad"] == 4 and load_bbox_encoder(out / "bbox_encoder.pt").cfg.input_pad == 4
    assert json.loads((out / "summary.json").read_text())["steps"] == 3
    assert json.loads((out / "masks_dataset.json").read_text())["dataset"]["edge_fraction"] == 0.5
    assert torch.load(out / "checkpoint.pt", weights_only=True)["fingerprint"]["dataset"]["edge_fraction"] == 0.5
    # another dataset into the same folder is refused (its masks belong to the edge dataset)
    other = generate_dataset(tmp_path / "t1", 40, seed=2, size=64, progress=False)
    r = _run("train_bbox_encoder.py", f"dataset={tmp_path / 't1'}", "model.input_pad=4", "steps=3", *common)
    assert r.returncode != 0 and "holds MONet masks of the dataset" in r.stdout + r.stderr, r.stderr[-2000:]
    assert len(other) == 40
    # a padding that leaves rows unseen is a clear error before any work
    r = _run("train_bbox_encoder.py", f"dataset={folder}", "model.input_pad=2", "steps=3", *common)
    assert r.returncode != 0 and "smallest padding that sees all of them is 4" in r.stdout + r.stderr
