"""GridDistance / EuclideanDistance against hand-computed distances.

Notation: h is the grid spacing. Two facts about an 8-neighbour (26-neighbour) grid are used throughout:

* between two vertices of a free grid the shortest path is the octile distance
  ``h * (sqrt(2) * min(|di|, |dj|) + |max - min|)`` (3-D: ``h * (sqrt(3) c + sqrt(2) (b - c) + (a - b))`` for the
  sorted offsets a >= b >= c); it equals the Euclidean length along an axis or a 45-degree diagonal and
  overestimates it by a factor <= sqrt(4 - 2 sqrt(2)) = 1.0824 in the worst direction (offset (1, sqrt(2) - 1));
* snapping a continuous point to its nearest vertex moves it by at most (h/2, h/2), whose octile norm is
  h / sqrt(2); two snapped points shift the distance by at most one cell diagonal h * sqrt(2).
"""
from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from bbhgg.graph import UNREACHABLE, EuclideanDistance, GoalDistance, GridDistance

SQ2, SQ3 = math.sqrt(2.0), math.sqrt(3.0)
OCTILE_MAX = math.sqrt(4.0 - 2.0 * SQ2)  # 1.0824
H = 0.05  # spacing of the 41 x 41 grid over (0, 0) +- (1, 1)

# a wall-like box whose edges lie midway between vertex lines (x = +-0.475, y = +-0.075): no rounding ambiguity,
# the blocked vertices are x in [-0.45, 0.45] x y in [-0.05, 0.05] and the nearest free ones sit h/2 outside it
WALL = (0.0, 0.0, 0.475, 0.075)
WALL_GROWN = (0.0, 0.0, 0.5, 0.1)  # the box through the free vertices next to WALL


@pytest.fixture(scope="module")
def free41():
    return GridDistance((0.0, 0.0), (1.0, 1.0), grid_size=41)


@pytest.fixture(scope="module")
def wall41():
    return GridDistance((0.0, 0.0), (1.0, 1.0), [WALL], grid_size=41)


def octile(di, dj, h=H):
    di, dj = np.abs(di), np.abs(dj)
    return h * (SQ2 * np.minimum(di, dj) + np.abs(di - dj))


def around_box(a, b, box):
    """Shortest path from a (below the box) to b (above it), both with x strictly between the box's x edges:
    straight to a bottom corner, up the side, straight to b; the shorter of the left and right routes."""
    cx, cy, hx, hy = box
    routes = []
    for x in (cx - hx, cx + hx):
        routes.append(math.dist(a, (x, cy - hy)) + 2 * hy + math.dist((x, cy + hy), b))
    return min(routes)


# free field ------------------------------------------------------------------------------------------------
def test_free_field_between_vertices_is_octile(free41):
    rng = np.random.default_rng(0)
    i = rng.integers(0, 41, size=(200, 2))
    j = rng.integers(0, 41, size=(200, 2))
    a, b = -1.0 + H * i, -1.0 + H * j
    d = free41(a, b)
    np.testing.assert_allclose(d, octile(i[:, 0] - j[:, 0], i[:, 1] - j[:, 1]), rtol=1e-5, atol=1e-6)
    e = np.linalg.norm(a - b, axis=-1)
    assert np.all(d >= e - 1e-5) and np.all(d <= OCTILE_MAX * e + 1e-5)
    # a few values by hand: 40 cells along x, the full diagonal, a knight-like (2, 1) step
    assert free41(np.array([-1.0, -1.0]), np.array([1.0, -1.0])) == pytest.approx(2.0, abs=1e-5)
    assert free41(np.array([-1.0, -1.0]), np.array([1.0, 1.0])) == pytest.approx(2 * SQ2, abs=1e-5)
    assert free41(np.array([0.0, 0.0]), np.array([0.1, 0.05])) == pytest.approx(0.05 * (SQ2 + 1), abs=1e-6)


def test_free_field_equals_euclidean_within_one_cell_diagonal_along_axes_and_diagonals(free41):
    # axis-aligned and 45-degree segments have no octile error: only snapping remains, <= h * sqrt(2)
    rng = np.random.default_rng(1)
    a = rng.uniform(-0.4, 0.2, size=(300, 2))
    direction = np.array([[1, 0], [0, 1], [1, 1], [1, -1], [-1, 1], [-1, 0]])[rng.integers(0, 6, 300)]
    b = a + rng.uniform(0.0, 0.55, size=(300, 1)) * direction / np.linalg.norm(direction, axis=1, keepdims=True)
    d, e = free41(a, b), np.linalg.norm(a - b, axis=-1)
    assert np.all(np.abs(b) <= 1.0)
    assert np.max(np.abs(d - e)) <= H * SQ2 + 1e-6


def test_free_field_any_direction_within_octile_bound(free41):
    rng = np.random.default_rng(2)
    a, b = rng.uniform(-1.0, 1.0, size=(2, 500, 2))
    d, e = free41(a, b), np.linalg.norm(a - b, axis=-1)
    assert np.all(d >= e - H * SQ2 - 1e-6)
    assert np.all(d <= OCTILE_MAX * e + H * SQ2 + 1e-6)
    # the bound is needed: in the worst direction the excess over Euclidean is far beyond one cell diagonal
    worst = free41(np.array([-1.0, -1.0]), np.array([1.0, -1.0 + 2 * (SQ2 - 1)]))
    assert worst - math.hypot(2.0, 2 * (SQ2 - 1)) > 2 * H * SQ2


def test_free_field_edge_count(free41):
    # 8-neighbour pairs of a 41 x 41 grid: 2 * 40 * 41 axis edges + 2 * 40 * 40 diagonal edges
    g = free41.sparse_graph()
    assert g.nnz == 2 * 40 * 41 + 2 * 40 * 40 == 6480
    assert sorted(np.unique(np.round(g.data, 9))) == pytest.approx([H, H * SQ2])


# around a box ----------------------------------------------------------------------------------------------
def test_around_wall_exact_grid_value_and_analytic_path(wall41):
    a, b = (-0.1, -0.5), (-0.1, 0.5)
    d = float(wall41(np.array(a), np.array(b)))
    # Grid: any path crosses the blocked rows y in {-0.05, 0, 0.05} at a free vertex with |x| >= 0.5, e.g.
    # (-0.5, 0); octile from A to it is 8 diagonal + 2 straight steps, same to B, and the path
    # A -> (-0.5, -0.1) -> (-0.5, 0.1) -> B (45-degree, vertical, 45-degree) attains it.
    assert d == pytest.approx(0.8 * SQ2 + 0.2, abs=1e-5)  # 1.33137
    assert around_box(a, b, WALL_GROWN) == pytest.approx(0.8 * SQ2 + 0.2, abs=1e-12)
    # Against the true box (corners (-0.475, +-0.075)): 2 * |(0.375, 0.425)| + 0.15 = 1.28358.
    # Lower bound: no grid edge enters the open box (its edges lie between vertex lines), so d >= analytic.
    # Upper bound: d is the path around the box grown by h/2; the wrapped side grows by h and each 45-degree
    # segment to a corner moved by (-h/2, -h/2) (perpendicular to it) does not grow: d - analytic <= h.
    analytic = around_box(a, b, WALL)
    assert analytic == pytest.approx(2 * math.hypot(0.375, 0.425) + 0.15, abs=1e-12)
    assert analytic <= d <= analytic + H + 1e-5
    assert d - analytic <= H * SQ2


@pytest.mark.parametrize("a, b", [((-0.3, -0.8), (0.2, 0.65)), ((0.35, -0.4), (0.1, 0.9)), ((0.0, -0.2), (0.0, 0.2))])
def test_around_wall_oblique_within_octile_bound(wall41, a, b):
    # A and B are vertices. The grid path is >= the true analytic path (edges never enter the box) and <=
    # 1.0824 x the analytic path around the grown box (a staircase on the far side of each tangent segment is a
    # free grid path), so both bounds can fail.
    d = float(wall41(np.array(a), np.array(b)))
    assert around_box(a, b, WALL) - 1e-6 <= d <= OCTILE_MAX * around_box(a, b, WALL_GROWN) + 1e-6


def test_graph_routes_around_wall_where_euclidean_does_not(wall41):
    a, b = np.array([-0.1, -0.5]), np.array([-0.1, 0.5])
    euclid = EuclideanDistance()(a, b)
    assert euclid == pytest.approx(1.0)
    assert wall41(a, b) - euclid == pytest.approx(0.8 * SQ2 - 0.8, abs=1e-5)  # the detour, 0.331
    # without the wall the graph agrees with Euclidean on this vertical segment
    free = GridDistance((0.0, 0.0), (1.0, 1.0), grid_size=41)
    assert free(a, b) == pytest.approx(1.0, abs=1e-6)


# special values --------------------------------------------------------------------------------------------
def test_blocked_outside_unreachable_and_self(wall41):
    free_pt, blocked_pt = np.array([0.5, 0.5]), np.array([0.0, 0.0])
    assert wall41(blocked_pt, free_pt) == UNREACHABLE
    assert wall41(free_pt, blocked_pt) == UNREACHABLE
    assert wall41(blocked_pt, np.array([0.2, 0.05])) == UNREACHABLE  # blocked to another blocked vertex
    assert wall41(blocked_pt, blocked_pt) == 0.0
    assert wall41(blocked_pt, np.array([0.01, -0.02])) == 0.0  # same (blocked) vertex after rounding
    assert wall41(free_pt, free_pt) == 0.0
    assert wall41(free_pt, free_pt + 0.02) == 0.0  # same vertex
    outside = np.array([1.2, 0.0])
    assert wall41(outside, free_pt) == UNREACHABLE
    assert wall41(outside, outside) == UNREACHABLE
    assert wall41(np.array([np.nan, 0.0]), free_pt) == UNREACHABLE
    assert wall41(np.array([1.0, 1.0]), np.array([1.0, -1.0])) == pytest.approx(2.0, abs=1e-5)  # the border is in
    assert wall41.vertex_index(np.array([[1.2, 0.0], [-1.0, -1.0], [1.0, 1.0]])).tolist() == [-1, 0, 41 * 41 - 1]


def test_disconnected_components_are_unreachable():
    split = GridDistance((0.0, 0.0), (1.0, 1.0), [(0.0, 0.0, 2.0, 0.075)], grid_size=41)  # wall across the field
    below, below2, above = np.array([0.0, -0.5]), np.array([0.3, -0.9]), np.array([0.0, 0.5])
    assert split(below, above) == UNREACHABLE
    assert split(below, below2) == pytest.approx(octile(6, 8), abs=1e-6)
    assert split.matrix.dtype == np.float32 and np.isfinite(split.matrix).all()


def test_inflation_and_inclusive_boundary():
    # a box between four vertices blocks nothing; inflated by 0.02 (half 0.03) it blocks those four
    small = (0.025, 0.025, 0.01, 0.01)
    assert GridDistance((0, 0), (1, 1), [small], grid_size=41).blocked.sum() == 0
    inflated = GridDistance((0, 0), (1, 1), [small], inflation=0.02, grid_size=41)
    assert inflated.blocked.sum() == 4
    assert inflated(np.array([0.05, 0.05]), np.array([0.5, 0.5])) == UNREACHABLE
    # edges on vertex lines: boundary inclusive -> 3 x 3 vertices
    assert GridDistance((0, 0), (1, 1), [(0.0, 0.0, 0.05, 0.05)], grid_size=41).blocked.sum() == 9


# types and shapes ------------------------------------------------------------------------------------------
def test_torch_and_numpy_inputs(wall41):
    a = np.array([[-0.1, -0.5], [0.0, 0.0], [0.5, 0.5]], dtype=np.float32)
    b = np.array([[-0.1, 0.5], [0.5, 0.5], [0.5, 0.5]], dtype=np.float32)
    d_np = wall41(a, b)
    assert isinstance(d_np, np.ndarray) and d_np.dtype == np.float32
    d_t = wall41(torch.from_numpy(a), torch.from_numpy(b))
    assert isinstance(d_t, torch.Tensor) and d_t.dtype == torch.float32 and d_t.device == torch.device("cpu")
    np.testing.assert_array_equal(d_t.numpy(), d_np)
    np.testing.assert_allclose(d_np, [0.8 * SQ2 + 0.2, UNREACHABLE, 0.0], rtol=1e-6)
    assert wall41(torch.from_numpy(a).double(), b).dtype == torch.float64  # mixed: torch out, float64 kept
    assert wall41(a.astype(np.float64), b).dtype == np.float64
    # a 3-D point on a 2-D graph uses only x, y
    np.testing.assert_array_equal(wall41(np.c_[a, np.full(3, 0.42)], b), d_np)


def test_broadcasting(wall41):
    rng = np.random.default_rng(3)
    a = rng.uniform(-1.1, 1.1, size=(5, 1, 3))
    b = rng.uniform(-1.1, 1.1, size=(1, 4, 2))
    d = wall41(a, b)
    assert d.shape == (5, 4)
    for i in range(5):
        for j in range(4):
            assert d[i, j] == wall41(a[i, 0], b[0, j])
    assert wall41(torch.as_tensor(a), torch.as_tensor(b[0])).shape == (5, 4)


@pytest.mark.parametrize("n, m", [(60, 7), (7, 60)])  # both orientations of the row-first gather
def test_pairwise_matches_elementwise(wall41, n, m):
    rng = np.random.default_rng(4)
    a = rng.uniform(-1.1, 1.1, size=(n, 3))
    b = rng.uniform(-1.1, 1.1, size=(m, 3))
    a[:3] = [[0.0, 0.0, 0.0], [0.0, 0.0, 0.0], [0.5, 0.5, 0.0]]  # blocked, blocked again, free
    b[:3] = [[0.01, 0.0, 0.0], [1.5, 0.0, 0.0], [0.5, 0.5, 0.0]]  # the same blocked vertex, outside, free
    p = wall41.pairwise(a, b)
    assert p.shape == (n, m)
    np.testing.assert_array_equal(p, wall41(a[:, None, :], b[None, :, :]))
    assert p[0, 0] == 0.0 and p[1, 0] == 0.0 and p[2, 2] == 0.0
    assert p[0, 1] == UNREACHABLE and p[0, 2] == UNREACHABLE
    pt = wall41.pairwise(torch.as_tensor(a, dtype=torch.float32), torch.as_tensor(b, dtype=torch.float32))
    assert isinstance(pt, torch.Tensor) and pt.shape == (n, m)
    np.testing.assert_array_equal(pt.numpy(), p.astype(np.float32))
    # leading dims in general: [*A, d] x [*B, d] -> [*A, *B]
    a2 = a[:6].reshape(2, 3, 3)
    p2 = wall41.pairwise(a2, b[:4].reshape(2, 2, 3))
    assert p2.shape == (2, 3, 2, 2)
    np.testing.assert_array_equal(p2.reshape(6, 4), p[:6, :4])


def test_euclidean_interface():
    eu = EuclideanDistance()
    assert isinstance(eu, GoalDistance) and isinstance(GridDistance((0, 0), (1, 1), grid_size=3), GoalDistance)
    a = torch.tensor([[0.0, 0.0, 0.0], [1.0, 1.0, 1.0]])
    b = torch.tensor([[3.0, 4.0, 0.0], [1.0, 1.0, 1.0], [0.0, 0.0, 12.0]])
    expected = torch.tensor([[5.0, SQ3, 12.0], [math.sqrt(14), 0.0, math.sqrt(123)]])
    torch.testing.assert_close(eu(a[:, None], b[None]), expected)
    torch.testing.assert_close(eu.pairwise(a, b), eu(a[:, None], b[None]))
    assert eu.pairwise(a, b)[1, 1] == 0.0  # exact, not the |a|^2 + |b|^2 - 2ab shortcut
    np.testing.assert_allclose(eu.pairwise(a.numpy(), b.numpy()), eu.pairwise(a, b).numpy(), rtol=1e-6)
    assert isinstance(eu(a.numpy(), b.numpy()[:2]), np.ndarray)
    assert EuclideanDistance(n_dims=2)(np.array([0.0, 0.0, 5.0]), np.array([3.0, 4.0])) == pytest.approx(5.0)
    with pytest.raises(ValueError, match="last dims"):
        eu(np.zeros(3), np.zeros(2))


# errors ----------------------------------------------------------------------------------------------------
@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(grid_size=1), "grid_size"),
        (dict(grid_size=(10, 1)), "grid_size"),
        (dict(grid_size=(10, 10, 10)), "grid_size"),
        (dict(obstacles=[(0.0, 0.0, 0.0, 0.1)]), "half extents > 0"),
        (dict(obstacles=[(0.0, 0.0, 0.1, -0.1)]), "half extents > 0"),
        (dict(obstacles=[(0.0, 0.0, 0.1)]), r"\[n, 4\]"),
        (dict(obstacles=[(0.0, 0.0, 1.0, 1.0)]), "no free cell"),
        (dict(obstacles=[(0.5, 0.0, 0.6, 1.0), (-0.5, 0.0, 0.6, 1.0)]), "no free cell"),
        (dict(obstacles=[(0.0, 0.0, 0.1, 0.1)], present=[True, False]), "present"),
        (dict(inflation=-0.01), "inflation"),
    ],
)
def test_errors(kwargs, match):
    with pytest.raises(ValueError, match=match):
        GridDistance((0.0, 0.0), (1.0, 1.0), **{"grid_size": 11, **kwargs})


def test_more_errors_and_present_mask():
    with pytest.raises(ValueError, match="length 2 or 3"):
        GridDistance((0.0,), (1.0,))
    with pytest.raises(ValueError, match="field half extents"):
        GridDistance((0.0, 0.0), (1.0, 0.0))
    g3 = GridDistance((0.0, 0.0, 0.0), (1.0, 1.0, 1.0), grid_size=3)
    with pytest.raises(ValueError, match="last dim of 3"):
        g3(np.zeros(2), np.zeros(2))
    # an absent (NaN) box is ignored, not checked
    boxes = [(np.nan,) * 4, (0.0, 0.0, 0.2, 0.2)]  # h = 0.2: the second box blocks 3 x 3 vertices
    g = GridDistance((0.0, 0.0), (1.0, 1.0), boxes, present=[False, True], grid_size=11)
    assert len(g.obstacles) == 1 and g.blocked.sum() == 9
    with pytest.raises(ValueError, match="box 0"):
        GridDistance((0.0, 0.0), (1.0, 1.0), [(np.nan,) * 4], grid_size=11)


# 3-D -------------------------------------------------------------------------------------------------------
def test_3d_26_neighbour_free_and_over_a_wall():
    g = GridDistance((0.0, 0.0, 0.0), (0.5, 0.5, 0.5), grid_size=11)  # h = 0.1
    o = np.zeros(3) - 0.5
    assert g(o, o + 0.1 * np.array([3, 2, 1])) == pytest.approx(0.1 * (SQ3 + SQ2 + 1), abs=1e-6)
    assert g(o, o + 1.0) == pytest.approx(SQ3, abs=1e-5)  # 10 body diagonals
    assert g(o, o + np.array([1.0, 0.0, 0.0])) == pytest.approx(1.0, abs=1e-6)
    # 26-neighbour pairs of a free 3 x 3 x 3 grid: 3*18 axis + 6*12 face-diagonal + 4*8 body-diagonal = 158
    assert GridDistance((0, 0, 0), (1, 1, 1), grid_size=3).sparse_graph().nnz == 158
    # a wall over the whole x range at y = 0 up to z = 0.35: the path must climb to z >= 0.4 to cross y = 0.
    # From (0, -0.3, -0.5) to (0, 0, 0.4) the offsets are (0, 3, 9) cells: 3 face diagonals + 6 steps.
    wall = GridDistance((0.0, 0.0, 0.0), (0.5, 0.5, 0.5), [(0.0, 0.0, -0.1, 1.0, 0.05, 0.45)], grid_size=11)
    a, b = np.array([0.0, -0.3, -0.5]), np.array([0.0, 0.3, -0.5])
    assert wall(a, b) == pytest.approx(2 * (0.3 * SQ2 + 0.6), abs=1e-5)  # 2.0485 vs Euclidean 0.6
    assert wall(a, np.array([0.0, 0.0, 0.0])) == UNREACHABLE  # inside the wall
    over = 2 * (0.3 * SQ2 + 0.6)
    np.testing.assert_allclose(wall.pairwise(np.stack([a, b]), np.stack([a, b])), [[0.0, over], [over, 0.0]], atol=1e-5)


def test_3d_default_grid_is_ghgg_size_and_lazy():
    g = GridDistance((1.3, 0.75, 0.5), (0.25, 0.35, 0.1))
    assert g.shape == (31, 31, 11) and g.n_vertices == 10571
    assert not g.is_built and g.nbytes == 10572**2 * 4  # 447 MB, not allocated yet


# the default 2-D graph -------------------------------------------------------------------------------------
@pytest.mark.slow
def test_default_100x100_graph_memory_shape_and_queries():
    """Sizes and answers only: the build and query times are benchmarks/hgg_cycle.py's (docs/benchmarks.md)."""
    g = GridDistance((1.3, 0.75), (0.25, 0.25))  # the push-task field, no obstacles: the largest matrix
    assert g.shape == (100, 100) and g.n_vertices == g.n_free == 10_000
    assert g.spacing == pytest.approx([0.5 / 99, 0.5 / 99])
    assert not g.is_built and g.nbytes == 10_001**2 * 4  # 400 MB in float32 (800 MB in float64)
    start, goal = np.array([1.05, 0.5, 0.42]), np.array([1.55, 1.0, 0.42])
    assert g(start, goal) == pytest.approx(0.5 * SQ2, abs=1e-5)  # the first query builds the matrix
    assert g.is_built and g.matrix.shape == (10_001, 10_001) and g.matrix.dtype == np.float32
    assert g.matrix.nbytes == g.nbytes
    assert g(start, np.array([1.55, 0.5])) == pytest.approx(0.5, abs=1e-5)
    # HGG's matching: 1000 trajectories x 101 points against 50 goals
    rng = np.random.default_rng(5)
    pool = torch.as_tensor(rng.uniform([1.05, 0.5, 0.42], [1.55, 1.0, 0.42], size=(1000 * 101, 3)), dtype=torch.float32)
    goals = torch.as_tensor(rng.uniform([1.05, 0.5, 0.42], [1.55, 1.0, 0.42], size=(50, 3)), dtype=torch.float32)
    d = g.pairwise(pool, goals)
    assert d.shape == (101_000, 50) and d.dtype == torch.float32
    e = torch.cdist(pool[:, :2], goals[:, :2])
    assert bool(((d >= e - 0.5 / 99 * SQ2 - 1e-5) & (d <= OCTILE_MAX * e + 0.5 / 99 * SQ2 + 1e-5)).all())
