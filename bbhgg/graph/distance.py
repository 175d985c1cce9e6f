"""Goal-space distances for HGG: a grid graph around box obstacles (G-HGG / Bbox-HGG) and plain Euclidean.

:class:`GridDistance` is the distance graph of docs/design.md ("Graph: 2-D grid 100 x 100 over the field,
8-neighbour, all-pairs shortest paths with ``scipy.sparse.csgraph``, unreachable = a large constant") and of
the G-HGG 3-D variant (31 x 31 x 11, 26-neighbour). Both rest on the same construction
(``reference/original-algorithm.md`` section 2):

* vertex ``(i, j[, k])`` sits at ``field_low + (i, j[, k]) * spacing`` with ``spacing = 2 * half / (n - 1)``;
* a vertex is *blocked* if it lies inside an obstacle box grown by ``inflation`` on every half extent,
  boundary inclusive (a tolerance of 1e-9 absorbs float rounding of vertex coordinates);
* edges join free vertices that differ by at most one step on every axis (8 neighbours in 2-D, 26 in 3-D),
  weighted by their Euclidean length; blocked vertices have no edges;
* all-pairs shortest paths (``scipy.sparse.csgraph.dijkstra``) give a dense matrix over the free vertices.

A query point maps to its nearest vertex by rounding each coordinate. Pairs whose vertices are not connected,
pairs with a blocked vertex and points outside the field rectangle get :data:`UNREACHABLE`; a vertex to itself
is always 0, blocked or not (as in the original ``DistanceGraph``).

Memory: the matrix is stored as float32 and only over free vertices plus one sentinel row and column
(``UNREACHABLE``, the target of blocked and outside points), ``(n_free + 1)**2 * 4`` bytes: at most
400 MB for the default 100 x 100 grid (10 000 vertices), 447 MB for 31 x 31 x 11. It is computed lazily on the
first query (or by :meth:`GridDistance.build`), row block by row block so the float64 scratch stays small.

Discretisation error (what the tests check): on a free field the graph distance between two vertices is the
octile distance, which overestimates the straight segment by a factor of at most
``sqrt(4 - 2 * sqrt(2)) = 1.0824`` (segments along an axis or a 45-degree diagonal are exact); snapping
each query point to its vertex adds at most one cell diagonal in total.
"""
from __future__ import annotations

import itertools
from collections.abc import Sequence
from typing import Protocol, runtime_checkable

import numpy as np
import scipy.sparse as sp
import torch
from scipy.sparse.csgraph import dijkstra
from scipy.spatial.distance import cdist

from bbhgg.graph._arrays import as_numpy, float_dtype, like

__all__ = ["UNREACHABLE", "GoalDistance", "GridDistance", "EuclideanDistance"]

UNREACHABLE = 9999.0
"""Distance reported for unreachable pairs, blocked vertices and points outside the field (the original's 9999)."""

_BOUNDARY_TOL = 1e-9  # metres (or whatever unit the field uses): boxes are boundary inclusive up to float rounding
_FIELD_TOL = 1e-6  # grid cells: how far a point may sit outside the field rectangle and still count as inside
DEFAULT_GRID_SIZE = {2: (100, 100), 3: (31, 31, 11)}


@runtime_checkable
class GoalDistance(Protocol):
    """What HGG needs from a goal distance: elementwise ``d(a, b)`` and the ``[N, M]`` matrix ``pairwise(a, b)``."""

    def __call__(self, a, b): ...

    def pairwise(self, a, b): ...


class GridDistance:
    """Shortest-path distance on a grid over a rectangular goal field with axis-aligned box obstacles.

    The dimension (2 or 3) is the length of ``field_center``. Boxes are centre plus half extents:
    ``(x, y, hx, hy)`` in 2-D (the library-wide convention), ``(x, y, z, hx, hy, hz)`` in 3-D. See the module
    docstring for the construction, the error bounds and the memory use.

    Args:
        field_center: centre of the field, ``(x, y)`` or ``(x, y, z)``.
        field_half_extents: half extents of the field, same length, all > 0.
        obstacles: ``[n, 4]`` (2-D) or ``[n, 6]`` (3-D) boxes, numpy or torch; empty for a free field.
            Defaults to no obstacles.

    Keyword Args:
        present (array-like of bool, optional): ``[n]`` mask; boxes where it is False are ignored (their values
            are not checked), so an :class:`~bbhgg.graph.regions.ObstacleRegions` result can be passed as
            ``obstacles=regions.boxes, present=regions.present``. Defaults to all present.
        inflation (float): added to every half extent of every box before blocking vertices (G-HGG used
            0.02, Bbox-HGG 0). Must be >= 0. Defaults to 0.
        grid_size (int or sequence of int, optional): vertices per axis, each >= 2. Defaults to 100 x 100 in
            2-D and 31 x 31 x 11 in 3-D.
        lazy (bool): compute the shortest paths on the first query instead of in the constructor.
            Defaults to True.
        chunk_size (int): Dijkstra sources per block while building. Defaults to 256.

    Raises:
        ValueError: on a grid size < 2, a non-positive field or box half extent, a negative inflation, boxes of
            the wrong width, or obstacles that block every vertex.

    Examples:
        >>> import numpy as np
        >>> wall = [[0.0, 0.0, 0.6, 0.05]]  # a wall across the middle of a 2 m x 2 m field
        >>> d = GridDistance((0.0, 0.0), (1.0, 1.0), wall, grid_size=21)
        >>> a, b = np.array([0.0, -0.5]), np.array([0.0, 0.5])
        >>> round(float(d(a, b)), 3), round(float(np.linalg.norm(a - b)), 3)  # around the wall end vs straight
        (1.814, 1.0)
        >>> float(d(a, np.array([0.0, 0.0])))  # a blocked point
        9999.0
        >>> d.pairwise(np.zeros((5, 3)) + [0.0, -0.5, 0.42], np.array([[0.0, 0.5], [0.1, -0.5]])).shape
        (5, 2)
    """

    def __init__(
        self,
        field_center: Sequence[float],
        field_half_extents: Sequence[float],
        obstacles=(),
        *,
        present=None,
        inflation: float = 0.0,
        grid_size: int | Sequence[int] | None = None,
        lazy: bool = True,
        chunk_size: int = 256,
    ) -> None:
        center = np.asarray(as_numpy(field_center), dtype=np.float64).reshape(-1)
        half = np.asarray(as_numpy(field_half_extents), dtype=np.float64).reshape(-1)
        if center.shape[0] not in (2, 3) or half.shape != center.shape:
            raise ValueError(
                f"field_center and field_half_extents must both have length 2 or 3, got {center.shape[0]} and "
                f"{half.shape[0]}"
            )
        if not np.all(half > 0):
            raise ValueError(f"field half extents must be > 0, got {half.tolist()}")
        self.ndim = int(center.shape[0])
        self.shape = _grid_shape(grid_size, self.ndim)
        if inflation < 0:
            raise ValueError(f"inflation must be >= 0, got {inflation}")
        self.inflation = float(inflation)
        self.chunk_size = int(chunk_size)
        self.field_center = center
        self.field_half_extents = half
        self.lower = center - half
        self.spacing = 2.0 * half / (np.asarray(self.shape) - 1)
        self.obstacles = _check_boxes(obstacles, present, self.ndim)

        self.blocked = self._blocked_vertices()
        free = ~self.blocked.reshape(-1)
        self.n_vertices = int(free.size)
        self.n_free = int(free.sum())
        if self.n_free == 0:
            raise ValueError(
                f"the obstacles (inflated by {self.inflation}) block all {self.n_vertices} grid vertices: no free cell"
            )
        # flat vertex id -> row of the matrix; blocked vertices and the 'outside' id n_vertices -> sentinel n_free
        self._row = np.full(self.n_vertices + 1, self.n_free, dtype=np.intp)
        self._row[:-1][free] = np.arange(self.n_free)
        self._strides = np.cumprod((1,) + self.shape[:0:-1])[::-1].astype(np.intp)  # C order
        self._matrix: np.ndarray | None = None
        if not lazy:
            self.build()

    # construction -----------------------------------------------------------------------------------------
    def _axes(self) -> list[np.ndarray]:
        return [self.lower[k] + self.spacing[k] * np.arange(self.shape[k]) for k in range(self.ndim)]

    def _blocked_vertices(self) -> np.ndarray:
        axes = self._axes()
        blocked = np.zeros(self.shape, dtype=bool)
        for box in self.obstacles:  # a loop over boxes (few), each one a slab assignment
            c, h = box[: self.ndim], box[self.ndim:] + self.inflation + _BOUNDARY_TOL
            blocked[np.ix_(*[np.abs(axes[k] - c[k]) <= h[k] for k in range(self.ndim)])] = True
        return blocked

    def _neighbour_offsets(self) -> list[tuple[int, ...]]:
        """One offset of each undirected neighbour pair: the lexicographically positive half (4 in 2-D, 13 in 3-D)."""
        offsets = itertools.product((-1, 0, 1), repeat=self.ndim)
        return [o for o in offsets if any(o) and o[next(i for i, v in enumerate(o) if v)] > 0]

    def sparse_graph(self) -> sp.csr_matrix:
        """The ``[n_free, n_free]`` edge weights, one entry per undirected edge, built without a loop over vertices."""
        free = ~self.blocked
        row = self._row[:-1].reshape(self.shape)
        src_ids, dst_ids, weights = [], [], []
        for off in self._neighbour_offsets():
            src = tuple(slice(max(0, -o), n - max(0, o)) for o, n in zip(off, self.shape))
            dst = tuple(slice(max(0, o), n - max(0, -o)) for o, n in zip(off, self.shape))
            both = free[src] & free[dst]
            src_ids.append(row[src][both])
            dst_ids.append(row[dst][both])
            weights.append(np.full(src_ids[-1].size, np.linalg.norm(np.asarray(off) * self.spacing)))
        return sp.csr_matrix(
            (np.concatenate(weights), (np.concatenate(src_ids), np.concatenate(dst_ids))),
            shape=(self.n_free, self.n_free),
        )

    def build(self) -> GridDistance:
        """Compute the all-pairs matrix now (otherwise the first query does). Returns ``self``."""
        if self._matrix is not None:
            return self
        graph = self.sparse_graph()
        f = self.n_free
        matrix = np.empty((f + 1, f + 1), dtype=np.float32)
        matrix[f, :] = UNREACHABLE
        matrix[:, f] = UNREACHABLE
        for start in range(0, f, self.chunk_size):
            stop = min(start + self.chunk_size, f)
            rows = dijkstra(graph, directed=False, indices=np.arange(start, stop))  # float64, inf = unreachable
            np.minimum(rows, UNREACHABLE, out=rows)
            matrix[start:stop, :f] = rows
        _symmetrize(matrix)  # d(u, v) and d(v, u) can differ in the last bit (summation order); pairwise relies on it
        self._matrix = matrix
        return self

    @property
    def is_built(self) -> bool:
        """Whether the all-pairs matrix has been computed."""
        return self._matrix is not None

    @property
    def matrix(self) -> np.ndarray:
        """``[n_free + 1, n_free + 1]`` float32 distances between free vertices; the last row/column is the sentinel."""
        return self.build()._matrix

    @property
    def nbytes(self) -> int:
        """Size of the all-pairs matrix in bytes (also before it is built)."""
        return (self.n_free + 1) ** 2 * np.dtype(np.float32).itemsize

    @property
    def vertices(self) -> np.ndarray:
        """``[*shape, ndim]`` coordinates of all grid vertices."""
        return np.stack(np.meshgrid(*self._axes(), indexing="ij"), axis=-1)

    # queries ----------------------------------------------------------------------------------------------
    def vertex_index(self, points) -> np.ndarray:
        """Flat (C-order) id of each point's nearest vertex, ``-1`` for points outside the field.

        Args:
            points: ``[..., d]`` with ``d`` = 2 or 3 for a 2-D graph (only x, y are used) and 3 for a 3-D graph.
        """
        ids = self._vertex_ids(points)
        return np.where(ids == self.n_vertices, -1, ids)

    def _vertex_ids(self, points) -> np.ndarray:
        p = as_numpy(points)
        if p.ndim == 0 or p.shape[-1] not in ((2, 3) if self.ndim == 2 else (3,)):
            allowed = "2 or 3" if self.ndim == 2 else "3"
            raise ValueError(f"points of a {self.ndim}-D graph need a last dim of {allowed}, got shape {p.shape}")
        rel = (p[..., : self.ndim].astype(np.float64) - self.lower) / self.spacing
        top = np.asarray(self.shape) - 1
        inside = np.all((rel >= -_FIELD_TOL) & (rel <= top + _FIELD_TOL), axis=-1)  # NaN -> outside
        idx = np.clip(np.rint(np.where(inside[..., None], rel, 0.0)), 0, top).astype(np.intp)
        return np.where(inside, idx @ self._strides, self.n_vertices)

    def _lookup(self, ids_a: np.ndarray, ids_b: np.ndarray) -> np.ndarray:
        d = self.matrix[self._row[ids_a], self._row[ids_b]]  # the one gather (broadcasting)
        if self.n_free < self.n_vertices:  # a blocked vertex to itself is 0 (free vertices already are)
            same = (ids_a == ids_b) & (ids_a != self.n_vertices)
            d = np.where(same, np.float32(0.0), d)
        return d

    def _pairwise_lookup(self, ids_a: np.ndarray, ids_b: np.ndarray) -> np.ndarray:
        """``[len(ids_a), len(ids_b)]``: first the few rows of the smaller side (contiguous, cache friendly), then
        one take along them; valid because the matrix is exactly symmetric. ~20x faster than a 2-D fancy index
        for HGG's 101 000 x 50."""
        rows_a, rows_b = self._row[ids_a], self._row[ids_b]
        m = self.matrix
        if rows_b.size <= rows_a.size:
            d = np.take(m[rows_b].T, rows_a, axis=0)
        else:
            d = np.take(m[rows_a], rows_b, axis=1)
        if self.n_free < self.n_vertices:  # blocked vertex to itself: patch only the rows of blocked points
            fix = np.flatnonzero((rows_a == self.n_free) & (ids_a != self.n_vertices))
            if fix.size:
                d[fix] = np.where(ids_a[fix, None] == ids_b[None, :], np.float32(0.0), d[fix])
        return d

    def __call__(self, a, b):
        """Graph distance between ``a`` and ``b``, broadcasting their leading dims.

        Args:
            a: ``[..., d]`` points, torch or numpy.
            b: ``[..., d]`` points, broadcastable with ``a``.

        Returns:
            ``broadcast(a.shape[:-1], b.shape[:-1])`` distances: torch (on ``a``'s or ``b``'s device) if an input
            is torch, else numpy; float64 if an input is float64, else float32.
        """
        d = self._lookup(self._vertex_ids(a), self._vertex_ids(b))
        return like(d.astype(float_dtype(a, b), copy=False), a, b)

    def pairwise(self, a, b):
        """All distances between the points of ``a`` and those of ``b`` (HGG's matching cost).

        Args:
            a: ``[N, d]`` points (any leading dims ``A``), torch or numpy.
            b: ``[M, d]`` points (any leading dims ``B``).

        Returns:
            ``[N, M]`` (in general ``[*A, *B]``) distances, typed as in :meth:`__call__`.
        """
        ids_a, ids_b = self._vertex_ids(a), self._vertex_ids(b)
        d = self._pairwise_lookup(ids_a.reshape(-1), ids_b.reshape(-1)).reshape(ids_a.shape + ids_b.shape)
        return like(d.astype(float_dtype(a, b), copy=False), a, b)

    def __repr__(self) -> str:
        return (
            f"{type(self).__name__}(shape={self.shape}, n_free={self.n_free}/{self.n_vertices}, "
            f"obstacles={len(self.obstacles)}, inflation={self.inflation}, built={self.is_built}, "
            f"nbytes={self.nbytes})"
        )


class EuclideanDistance:
    """Straight-line distance with the same interface as :class:`GridDistance` (plain HGG).

    Args:
        n_dims (int, optional): use only the first ``n_dims`` coordinates (e.g. 2 for x, y). Defaults to all,
            in which case both inputs must have the same last dim.

    Examples:
        >>> import torch
        >>> d = EuclideanDistance()
        >>> d(torch.tensor([0.0, 0.0, 0.0]), torch.tensor([3.0, 4.0, 0.0]))
        tensor(5.)
        >>> d.pairwise(torch.zeros(4, 3), torch.ones(2, 3)).shape
        torch.Size([4, 2])
    """

    def __init__(self, n_dims: int | None = None) -> None:
        self.n_dims = n_dims

    def _prepare(self, a, b):
        if isinstance(a, torch.Tensor) or isinstance(b, torch.Tensor):
            ref = a if isinstance(a, torch.Tensor) else b
            a, b = (torch.as_tensor(x, device=ref.device) for x in (a, b))
            dtype = torch.float64 if torch.float64 in (a.dtype, b.dtype) else torch.get_default_dtype()
            a, b = a.to(dtype), b.to(dtype)
        else:
            dtype = float_dtype(a, b)
            a, b = np.asarray(a, dtype=dtype), np.asarray(b, dtype=dtype)
        if self.n_dims is not None:
            a, b = a[..., : self.n_dims], b[..., : self.n_dims]
        if a.shape[-1] != b.shape[-1]:
            raise ValueError(f"last dims differ: {tuple(a.shape)} vs {tuple(b.shape)} (set n_dims to compare a prefix)")
        return a, b

    def __call__(self, a, b):
        """Euclidean distance, broadcasting leading dims; torch in, torch out, numpy in, numpy out.

        Args:
            a: ``[..., d]`` points.
            b: ``[..., d]`` points, broadcastable with ``a``.
        """
        a, b = self._prepare(a, b)
        if isinstance(a, torch.Tensor):
            return torch.linalg.vector_norm(a - b, dim=-1)
        return np.linalg.norm(a - b, axis=-1)

    def pairwise(self, a, b):
        """``[N, M]`` (in general ``[*A, *B]``) matrix of distances between the points of ``a`` and ``b``.

        Args:
            a: ``[N, d]`` points.
            b: ``[M, d]`` points.
        """
        a, b = self._prepare(a, b)
        out_shape = tuple(a.shape[:-1]) + tuple(b.shape[:-1])
        a2, b2 = a.reshape(-1, a.shape[-1]), b.reshape(-1, b.shape[-1])
        if isinstance(a, torch.Tensor):  # exact (no |a|^2 + |b|^2 - 2ab shortcut, which is not 0 for a == b)
            return torch.cdist(a2, b2, compute_mode="donot_use_mm_for_euclid_dist").reshape(out_shape)
        return cdist(a2, b2).astype(a.dtype, copy=False).reshape(out_shape)


def _symmetrize(m: np.ndarray, block: int = 1024) -> None:
    """In place ``m = min(m, m.T)``, block by block (no full-size temporary)."""
    n = m.shape[0]
    for i in range(0, n, block):
        for j in range(i, n, block):
            low = np.minimum(m[i : i + block, j : j + block], m[j : j + block, i : i + block].T)
            m[i : i + block, j : j + block] = low
            m[j : j + block, i : i + block] = low.T


def _grid_shape(grid_size, ndim: int) -> tuple[int, ...]:
    if grid_size is None:
        return DEFAULT_GRID_SIZE[ndim]
    sizes = (grid_size,) * ndim if np.ndim(grid_size) == 0 else tuple(grid_size)
    if len(sizes) != ndim:
        raise ValueError(f"grid_size needs {ndim} entries for a {ndim}-D field, got {sizes}")
    if any(int(n) != n or n < 2 for n in sizes):
        raise ValueError(f"grid_size must be integers >= 2 on every axis, got {sizes}")
    return tuple(int(n) for n in sizes)


def _check_boxes(obstacles, present, ndim: int) -> np.ndarray:
    boxes = np.asarray(as_numpy(obstacles), dtype=np.float64)
    width = 2 * ndim
    if boxes.size == 0:
        boxes = boxes.reshape(0, width)
    if boxes.ndim == 1:
        boxes = boxes.reshape(1, -1)
    if boxes.ndim != 2 or boxes.shape[1] != width:
        layout = "(x, y, hx, hy)" if ndim == 2 else "(x, y, z, hx, hy, hz)"
        raise ValueError(f"a {ndim}-D graph takes boxes [n, {width}] = {layout}, got shape {boxes.shape}")
    mask = np.ones(boxes.shape[0], dtype=bool)
    if present is not None:
        mask = np.asarray(as_numpy(present), dtype=bool).reshape(-1)
        if mask.shape[0] != boxes.shape[0]:
            raise ValueError(f"present has {mask.shape[0]} entries for {boxes.shape[0]} boxes")
    bad = mask & ~(np.all(boxes[:, ndim:] > 0, axis=1) & np.all(np.isfinite(boxes), axis=1))
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise ValueError(f"box {i} = {boxes[i].tolist()} needs finite values and half extents > 0")
    return boxes[mask]
