"""Static obstacle regions for the distance graph, estimated from boxes observed over rollouts (paper eq. 11-12).

A moving obstacle has no single box, so before training the obstacle boxes are recorded over a few
random-action rollouts (``reference/original-algorithm.md`` section 2.2) and each obstacle is reduced to one
static box:

* :func:`always_occupied_regions` (the paper's eq. 11-12, the original ``subst``/``substReal``, Bbox-HGG and
  Real): the region the obstacle covers at *every* observed step, i.e. the intersection of all observed boxes,
  each taken with the obstacle's mean half size::

      left  = max_t x_t - mean_t hx_t        right = min_t x_t + mean_t hx_t
      down  = max_t y_t - mean_t hy_t        up    = min_t y_t + mean_t hy_t

  kept only if ``right > left`` and ``up > down``. A static wall stays as it is, a moving obstacle shrinks to
  its always-covered core, and one that travels farther than its own width vanishes.
* :func:`union_hull_regions` (the original ``realCoords``/``multipleReal``, a G-HGG-style baseline): the swept
  rectangle ``[min_t x_t - mean hx, max_t x_t + mean hx] x [min_t y_t - mean hy, max_t y_t + mean hy]``,
  treated as static.

Both return an :class:`ObstacleRegions` of boxes in the library's ``(x, y, hx, hy)`` convention plus a
``present`` mask; absent boxes are NaN. ``GridDistance(center, half, regions.boxes, present=regions.present)``
builds the graph directly.
"""
from __future__ import annotations

from typing import Literal, NamedTuple

import numpy as np

from bbhgg.graph._arrays import as_numpy, like

__all__ = ["ObstacleRegions", "always_occupied_regions", "union_hull_regions", "obstacle_regions"]


class ObstacleRegions(NamedTuple):
    """Per-obstacle static boxes: ``boxes`` ``[n, 4]`` as ``(x, y, hx, hy)`` (NaN where absent), ``present`` ``[n]``."""

    boxes: object
    present: object


def always_occupied_regions(observed_boxes, valid=None) -> ObstacleRegions:
    """Per obstacle, the region it occupies at every observed step (paper eq. 11-12); see the module docstring.

    Args:
        observed_boxes: ``[T, n_obstacles, 4]`` boxes ``(x, y, hx, hy)``, or ``[..., T, n_obstacles, 4]``
            (all leading dims are pooled, e.g. episodes x steps), numpy or torch.
        valid (array-like of bool, optional): ``[..., T, n_obstacles]`` mask of the observations to use (e.g. the
            encoder's presence); rows with a non-finite value are always dropped. An obstacle without a single
            valid observation is absent. Defaults to all observations.

    Returns:
        :class:`ObstacleRegions` with ``boxes`` ``[n_obstacles, 4]`` and ``present`` ``[n_obstacles]``, torch if
        the input is torch (same dtype and device), else numpy.

    Examples:
        >>> import numpy as np
        >>> t = np.linspace(0.0, 1.0, 11)
        >>> bar = np.stack([1.3 + 0.04 * t, 0.75 + 0 * t, 0.09 + 0 * t, 0.03 + 0 * t], -1)  # moves 4 cm in x
        >>> wide = np.stack([1.0 + 0.4 * t, 0.6 + 0 * t, 0.09 + 0 * t, 0.03 + 0 * t], -1)  # moves 40 cm in x
        >>> regions = always_occupied_regions(np.stack([bar, wide], axis=1))  # [T=11, n=2, 4]
        >>> np.round(regions.boxes[0], 3).tolist(), regions.present.tolist()
        ([1.32, 0.75, 0.07, 0.03], [True, False])
    """
    return _reduce(observed_boxes, valid, always=True)


def union_hull_regions(observed_boxes, valid=None) -> ObstacleRegions:
    """Per obstacle, the rectangle swept over all observed steps (mean half size); see the module docstring.

    Args:
        observed_boxes: ``[T, n_obstacles, 4]`` or ``[..., T, n_obstacles, 4]`` boxes ``(x, y, hx, hy)``.
        valid (array-like of bool, optional): ``[..., T, n_obstacles]`` mask of the observations to use.
            Defaults to all observations.

    Returns:
        :class:`ObstacleRegions`, as :func:`always_occupied_regions`.

    Examples:
        >>> import torch
        >>> t = torch.linspace(0.0, 1.0, 11, dtype=torch.float64)
        >>> bar = torch.stack([1.0 + 0.4 * t, 0.6 + 0 * t, 0.09 + 0 * t, 0.03 + 0 * t], -1)[:, None]  # [11, 1, 4]
        >>> union_hull_regions(bar).boxes.round(decimals=3)
        tensor([[1.2000, 0.6000, 0.2900, 0.0300]], dtype=torch.float64)
    """
    return _reduce(observed_boxes, valid, always=False)


def obstacle_regions(
    observed_boxes, method: Literal["always_occupied", "union_hull"] = "always_occupied", valid=None
) -> ObstacleRegions:
    """Dispatch by name (for configs): ``"always_occupied"`` (Bbox-HGG, eq. 11-12) or ``"union_hull"``.

    Args:
        observed_boxes: ``[..., T, n_obstacles, 4]`` boxes ``(x, y, hx, hy)``.
        method: which estimator. Defaults to ``"always_occupied"``.
        valid (array-like of bool, optional): observation mask, as in :func:`always_occupied_regions`.

    Examples:
        >>> import numpy as np
        >>> wall = np.tile([[[1.3, 0.51, 0.30, 0.02]]], (5, 1, 1))  # a static wall seen 5 times
        >>> np.round(obstacle_regions(wall, "union_hull").boxes, 6).tolist()
        [[1.3, 0.51, 0.3, 0.02]]
    """
    if method == "always_occupied":
        return always_occupied_regions(observed_boxes, valid)
    if method == "union_hull":
        return union_hull_regions(observed_boxes, valid)
    raise ValueError(f"method must be 'always_occupied' or 'union_hull', got {method!r}")


def _reduce(observed_boxes, valid, always: bool) -> ObstacleRegions:
    raw = as_numpy(observed_boxes)
    if raw.ndim < 3 or raw.shape[-1] != 4:
        raise ValueError(
            f"observed boxes must be [..., T, n_obstacles, 4] = (x, y, hx, hy), got shape {tuple(raw.shape)}"
        )
    n = raw.shape[-2]
    boxes = raw.reshape(-1, n, 4).astype(np.float64)
    ok = np.all(np.isfinite(boxes), axis=-1)
    if valid is not None:
        mask = np.asarray(as_numpy(valid), dtype=bool)
        if mask.shape != raw.shape[:-1]:
            raise ValueError(f"valid must have shape {tuple(raw.shape[:-1])}, got {tuple(mask.shape)}")
        ok &= mask.reshape(-1, n)
    count = ok.sum(axis=0)
    with np.errstate(invalid="ignore", divide="ignore"):
        half = np.where(ok[..., None], boxes[..., 2:], 0.0).sum(axis=0) / count[:, None]  # mean half size [n, 2]
    centre = boxes[..., :2]
    hi = np.where(ok[..., None], centre, -np.inf).max(axis=0, initial=-np.inf)  # max_t x_t, max_t y_t
    lo = np.where(ok[..., None], centre, np.inf).min(axis=0, initial=np.inf)  # min_t x_t, min_t y_t
    if always:
        low_edge, high_edge = hi - half, lo + half
    else:
        low_edge, high_edge = lo - half, hi + half
    present = (count > 0) & np.all(high_edge > low_edge, axis=-1)
    out = np.concatenate([(low_edge + high_edge) / 2.0, (high_edge - low_edge) / 2.0], axis=-1)
    out[~present] = np.nan
    dtype = raw.dtype if np.issubdtype(raw.dtype, np.floating) else np.float64
    return ObstacleRegions(like(out.astype(dtype), observed_boxes), like(present, observed_boxes))
