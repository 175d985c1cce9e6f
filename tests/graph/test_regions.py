"""Obstacle-region estimates (paper eq. 11-12 and the union hull) against boxes worked out by hand."""
from __future__ import annotations

import numpy as np
import pytest
import torch

from bbhgg.graph import (
    UNREACHABLE,
    GridDistance,
    always_occupied_regions,
    obstacle_regions,
    union_hull_regions,
)

T = 21


def sweep(x0, x1, y0, y1, hx, hy, steps=T):
    """[steps, 4] boxes moving linearly from (x0, y0) to (x1, y1)."""
    s = np.linspace(0.0, 1.0, steps)
    return np.stack([x0 + (x1 - x0) * s, y0 + (y1 - y0) * s, np.full(steps, hx), np.full(steps, hy)], axis=-1)


def test_static_box_is_itself():
    box = np.array([1.30, 0.51, 0.30, 0.02])
    seen = np.tile(box, (T, 1, 1))  # [T, 1, 4]
    for fn in (always_occupied_regions, union_hull_regions):
        regions = fn(seen)
        assert regions.boxes.shape == (1, 4) and regions.present.tolist() == [True]
        np.testing.assert_allclose(regions.boxes[0], box, atol=1e-12)


def test_bar_sweeping_less_than_its_width_keeps_its_core():
    # x from 1.30 to 1.34 with half sizes alternating 0.08 / 0.10 (mean 0.09), y fixed:
    # left = 1.34 - 0.09 = 1.25, right = 1.30 + 0.09 = 1.39 -> centre 1.32, half 0.07; y: 0.75 +- 0.03
    seen = sweep(1.30, 1.34, 0.75, 0.75, 0.09, 0.03, steps=22)
    seen[::2, 2], seen[1::2, 2] = 0.08, 0.10  # 11 frames of each
    assert seen[:, 2].mean() == pytest.approx(0.09)
    regions = always_occupied_regions(seen[:, None])
    assert regions.present.tolist() == [True]
    np.testing.assert_allclose(regions.boxes[0], [1.32, 0.75, 0.07, 0.03], atol=1e-12)
    # the union hull of the same sweep: 1.30 - 0.09 = 1.21 .. 1.34 + 0.09 = 1.43 -> centre 1.32, half 0.11
    np.testing.assert_allclose(union_hull_regions(seen[:, None]).boxes[0], [1.32, 0.75, 0.11, 0.03], atol=1e-12)


def test_bar_travelling_farther_than_its_width_vanishes():
    # FetchMovingObstacle: x centre over [1.14, 1.46], half 0.09: left 1.37 > right 1.23 -> empty
    seen = sweep(1.14, 1.46, 0.75, 0.75, 0.09, 0.03)[:, None]
    regions = always_occupied_regions(seen)
    assert regions.present.tolist() == [False]
    assert np.isnan(regions.boxes).all()
    # a travel of exactly its width leaves a zero-width intersection, which is empty too (strict >)
    touching = always_occupied_regions(sweep(0.0, 0.5, 0.0, 0.0, 0.25, 0.25)[:, None])
    assert touching.present.tolist() == [False]


def test_union_hull_is_the_swept_rectangle():
    # MovingObstacle: the swept area is x 1.05 .. 1.55 (the travel extent of paper Table IV), y 0.72 .. 0.78
    moving = union_hull_regions(sweep(1.14, 1.46, 0.75, 0.75, 0.09, 0.03)[:, None])
    assert moving.present.tolist() == [True]
    np.testing.assert_allclose(moving.boxes[0], [1.30, 0.75, 0.25, 0.03], atol=1e-12)
    # SlideObstacle moves in y over [0.48, 1.02], half (0.04, 0.17): swept y 0.31 .. 1.19, always-region empty
    slide = sweep(1.26, 1.26, 0.48, 1.02, 0.04, 0.17)[:, None]
    np.testing.assert_allclose(union_hull_regions(slide).boxes[0], [1.26, 0.75, 0.04, 0.44], atol=1e-12)
    assert always_occupied_regions(slide).present.tolist() == [False]
    # a diagonal sweep grows both axes
    diag = union_hull_regions(sweep(0.0, 0.2, 0.0, 0.1, 0.05, 0.02)[:, None])
    np.testing.assert_allclose(diag.boxes[0], [0.1, 0.05, 0.15, 0.07], atol=1e-12)


def test_several_obstacles_and_episodes_pooled():
    # FetchMovingCom: blue moving x in [1.33, 1.46] (half 0.09) at y 0.872, static purple and yellow.
    # Two episodes cover x in [1.33, 1.40] and [1.38, 1.46]; pooled, the blue core is
    # left = 1.46 - 0.09 = 1.37, right = 1.33 + 0.09 = 1.42 -> (1.395, 0.872, 0.025, 0.025).
    purple, yellow = (1.30, 0.51, 0.30, 0.02), (1.185, 0.68, 0.02, 0.15)
    episodes = []
    for x0, x1 in ((1.33, 1.40), (1.46, 1.38)):
        blue = sweep(x0, x1, 0.872, 0.872, 0.09, 0.025)
        episodes.append(np.stack([blue, np.tile(purple, (T, 1)), np.tile(yellow, (T, 1))], axis=1))
    seen = np.stack(episodes)  # [2, T, 3, 4]
    regions = always_occupied_regions(seen)
    assert regions.boxes.shape == (3, 4) and regions.present.tolist() == [True, True, True]
    np.testing.assert_allclose(regions.boxes, [[1.395, 0.872, 0.025, 0.025], purple, yellow], atol=1e-12)
    # only one episode: x in [1.33, 1.40] -> left 1.31, right 1.42 -> (1.365, .., 0.055, ..)
    np.testing.assert_allclose(always_occupied_regions(seen[0]).boxes[0], [1.365, 0.872, 0.055, 0.025], atol=1e-12)
    hull = obstacle_regions(seen, "union_hull")
    np.testing.assert_allclose(hull.boxes, [[1.395, 0.872, 0.155, 0.025], purple, yellow], atol=1e-12)


def test_torch_in_torch_out_and_valid_mask():
    seen = np.stack([sweep(1.30, 1.34, 0.75, 0.75, 0.09, 0.03), sweep(1.14, 1.46, 0.6, 0.6, 0.09, 0.03)], axis=1)
    t = torch.as_tensor(seen, dtype=torch.float32)
    regions = always_occupied_regions(t)
    assert isinstance(regions.boxes, torch.Tensor) and regions.boxes.dtype == torch.float32
    assert isinstance(regions.present, torch.Tensor) and regions.present.dtype == torch.bool
    assert regions.present.tolist() == [True, False]
    torch.testing.assert_close(regions.boxes[0], torch.tensor([1.32, 0.75, 0.07, 0.03]))
    # a wild frame is ignored when masked out (or NaN); no valid frame at all -> absent
    wild = seen.copy()
    wild[3, 0] = [2.0, 2.0, 0.5, 0.5]
    valid = np.ones(seen.shape[:2], dtype=bool)
    valid[3, 0] = False
    np.testing.assert_allclose(always_occupied_regions(wild, valid).boxes[0], [1.32, 0.75, 0.07, 0.03], atol=1e-12)
    assert always_occupied_regions(wild).present.tolist() == [False, False]  # unmasked, it breaks the core
    wild[3, 0] = np.nan
    np.testing.assert_allclose(always_occupied_regions(wild).boxes[0], [1.32, 0.75, 0.07, 0.03], atol=1e-12)
    valid[:, 1] = False
    assert union_hull_regions(seen, valid).present.tolist() == [True, False]


def test_errors():
    with pytest.raises(ValueError, match=r"\[..., T, n_obstacles, 4\]"):
        always_occupied_regions(np.zeros((5, 4)))  # [T, 4] of one obstacle is ambiguous: ask for [T, 1, 4]
    with pytest.raises(ValueError, match=r"\[..., T, n_obstacles, 4\]"):
        always_occupied_regions(np.zeros((5, 1, 6)))
    with pytest.raises(ValueError, match="valid"):
        always_occupied_regions(np.zeros((5, 1, 4)), valid=np.ones((5,), dtype=bool))
    with pytest.raises(ValueError, match="method"):
        obstacle_regions(np.zeros((5, 1, 4)), "subst")


def test_regions_feed_the_graph():
    # MovingObstacle on the push field (41 x 41, h = 0.0125): the always-occupied region is empty, so the graph is
    # the free field; the union hull spans the whole field width (1.05 .. 1.55, both border columns included) and
    # cuts start from goal -- G-HGG's failure mode with moving obstacles.
    field = ((1.3, 0.75), (0.25, 0.25))
    seen = sweep(1.14, 1.46, 0.75, 0.75, 0.09, 0.03)[:, None]
    start, goal = np.array([1.30, 0.925, 0.42]), np.array([1.30, 0.575, 0.42])  # on vertices
    always = always_occupied_regions(seen)
    g_always = GridDistance(*field, always.boxes, present=always.present, grid_size=41)
    assert g_always.blocked.sum() == 0
    assert g_always(start, goal) == pytest.approx(0.35, abs=1e-5)
    hull = union_hull_regions(seen)
    g_hull = GridDistance(*field, hull.boxes, present=hull.present, grid_size=41)
    assert g_hull.blocked.sum() == 41 * 5  # y rows 0.725, 0.7375, 0.75, 0.7625, 0.775 (|y - 0.75| <= 0.03)
    assert g_hull(start, goal) == UNREACHABLE
    # torch regions work as well
    t = always_occupied_regions(torch.as_tensor(seen))
    assert GridDistance(*field, t.boxes, present=t.present, grid_size=41).blocked.sum() == 0
