"""The object dataset: what is saved agrees with what is rendered; resumable; half-written folders are caught."""
from __future__ import annotations

import json

import numpy as np
import pytest

from bbhgg.perception.dataset import COLOURS, ObjectDataset, generate_dataset, mask_boxes, sample_scene


def test_layouts_follow_the_spec():
    counts, shapes = [], []
    for i in range(400):
        s = sample_scene(np.random.default_rng([0, i]))
        counts.append(len(s.slots))
        shapes += s.shapes
        assert len(set(s.colours)) == len(s.colours)                 # distinct colours
        for shape, size, pos in zip(s.shapes, s.size, s.pos):
            if shape == 0:
                lo, hi = sorted(size[:2])
                assert 0.02 <= lo <= 0.04 and 0.08 <= hi <= 0.25 and 0.02 <= size[2] <= 0.035
                assert np.all(np.abs(np.array(pos[:2]) - [1.3, 0.75]) <= 0.25 - np.array(size[:2]) + 1e-9)
            elif shape == 1:
                assert 0.035 <= size[0] <= 0.08 and 0.02 <= size[1] <= 0.035
            else:
                assert 0.02 <= size[0] <= 0.035 and size[0] == size[1] == size[2]
    assert max(counts) <= 4 and min(counts) == 0
    n_rect = np.bincount([sum(1 for x in sample_scene(np.random.default_rng([1, i])).shapes if x == 0)
                          for i in range(2000)], minlength=4) / 2000
    np.testing.assert_allclose(n_rect, [0.3, 0.2, 0.3, 0.2], atol=0.04)
    assert set(shapes) == {0, 1, 2}


@pytest.fixture(scope="module")
def small(tmp_path_factory):
    folder = tmp_path_factory.mktemp("ds")
    return generate_dataset(folder, 96, seed=3, size=48, chunk=32, progress=False), folder


def test_saved_boxes_and_masks_agree_with_the_images(small):
    ds, _ = small
    assert ds.images.shape == (96, 48, 48, 3) and ds.images.dtype == np.uint8
    bg = np.array([112, 217, 143])
    for i in range(len(ds)):
        img, mask = ds.images[i].astype(int), ds.masks[i]
        # background pixels away from object edges (RGB is anti-aliased, the segmentation is not) show the
        # background colour
        free = mask == 0
        inner = free.copy()
        inner[1:] &= free[:-1]
        inner[:-1] &= free[1:]
        inner[:, 1:] &= free[:, :-1]
        inner[:, :-1] &= free[:, 1:]
        assert (np.abs(img[inner] - bg).max(-1) <= 2).mean() > 0.99
        for k in range(4):
            pix = mask == k + 1
            assert ds.present[i, k] == pix.any()
            if not pix.any():
                continue
            # the object's pixels carry (shades of) its colour: of the four colours, its own has the nearest hue
            palette = np.array([c[:3] for c in COLOURS])
            palette = palette / np.linalg.norm(palette, axis=1, keepdims=True)
            mean = img[pix].mean(0)
            assert np.argmax(palette @ (mean / np.linalg.norm(mean))) == ds.colour[i, k]
            # the saved box spans exactly the object's pixel centres
            rows, cols = np.nonzero(pix)
            cx, cy, sx, sy = ds.boxes[i, k]
            u = (np.array([cx - sx, cx + sx]) + 1) / 2 * 47
            v = (np.array([cy - sy, cy + sy]) + 1) / 2 * 47
            np.testing.assert_allclose(u, [cols.min(), cols.max()], atol=1e-4)
            np.testing.assert_allclose(v, [rows.min(), rows.max()], atol=1e-4)


def test_mask_boxes_by_hand():
    mask = np.zeros((5, 5), np.uint8)
    mask[1:3, 2:5] = 2
    boxes, present = mask_boxes(mask)
    assert present.tolist() == [False, True, False, False]
    np.testing.assert_allclose(boxes[1], [0.5, -0.25, 0.5, 0.25])


def test_resume_writes_what_an_uninterrupted_run_writes(small, tmp_path):
    ds, _ = small
    folder = tmp_path / "resumed"
    generate_dataset(folder, 96, seed=3, size=48, chunk=32, progress=False)
    meta = json.loads((folder / "progress.json").read_text())
    meta["done"] = 32                                  # as if killed after the first chunk
    (folder / "progress.json").write_text(json.dumps(meta))
    images = np.load(folder / "images.npy", mmap_mode="r+")
    images[32:] = 0
    images.flush()
    del images
    with pytest.raises(ValueError, match="half written: 32 of 96"):
        ObjectDataset(folder)
    again = generate_dataset(folder, 96, seed=3, size=48, chunk=32, progress=False)
    np.testing.assert_array_equal(again.images, ds.images)
    np.testing.assert_array_equal(again.boxes, ds.boxes)


def test_bad_folders(small, tmp_path):
    _, folder = small
    with pytest.raises(ValueError, match="holds a dataset of"):
        generate_dataset(folder, 50, seed=3, size=48, progress=False)
    broken = tmp_path / "broken"
    broken.mkdir()
    np.save(broken / "images.npy", np.zeros(3))
    with pytest.raises(ValueError, match="no progress.json"):
        generate_dataset(broken, 10, progress=False)
    with pytest.raises(FileNotFoundError):
        ObjectDataset(tmp_path / "nothing")
    with pytest.raises(ValueError, match="n must be positive"):
        generate_dataset(tmp_path / "x", 0)
