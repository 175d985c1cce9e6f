"""Axis-aligned 2-D box geometry in torch, for boxes ``(x, y, hx, hy)`` (centre and half extents).

All functions broadcast over leading dimensions and are plain tensor ops (no Python loop over boxes), so they
serve a batch of envs, a replay batch or a single pair alike. They are the torch side of the env's numpy
``boxes_overlap`` (``bbhgg/envs/_kinematics.py``) and follow the same convention: touching counts as overlap.

Examples:
    >>> import torch
    >>> puck = torch.tensor([0.0, 0.0, 0.5, 0.5])
    >>> bar = torch.tensor([[2.0, 0.0, 0.5, 0.5], [2.0, 2.0, 0.5, 0.5], [1.0, 0.0, 0.5, 0.5]])
    >>> box_distance(puck, bar)
    tensor([1.0000, 1.4142, 0.0000])
    >>> boxes_overlap(puck, bar)
    tensor([False, False,  True])
"""
from __future__ import annotations

import torch

__all__ = ["box_gap", "box_distance", "boxes_overlap", "box_corners", "corner_distances", "bearing"]


def box_gap(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """Per-axis gap ``max(|dc| - (h_a + h_b), 0)`` between boxes ``a`` and ``b``: ``[..., 2]`` (gx, gy).

    Args:
        a: ``[..., 4]`` boxes ``(x, y, hx, hy)``.
        b: ``[..., 4]`` boxes, broadcastable against ``a``.

    Examples:
        >>> box_gap(torch.tensor([0.0, 0.0, 1.0, 1.0]), torch.tensor([3.0, -1.5, 1.0, 1.0]))
        tensor([1., 0.])
    """
    return ((a[..., :2] - b[..., :2]).abs() - (a[..., 2:4] + b[..., 2:4])).clamp_min(0.0)


def box_distance(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """Minimal Euclidean distance between two axis-aligned boxes, ``[...]``; 0 when they overlap or touch.

    ``d = hypot(gx, gy)`` of :func:`box_gap`. ``hypot`` (not ``sqrt(gx**2 + gy**2)``) keeps a tiny positive gap
    positive, so ``d == 0`` exactly when :func:`boxes_overlap` is True, and ``d`` is symmetric in the boxes
    and in the axes.

    Args:
        a: ``[..., 4]`` boxes ``(x, y, hx, hy)``.
        b: ``[..., 4]`` boxes, broadcastable against ``a``.

    Examples:
        >>> box_distance(torch.tensor([0.0, 0.0, 1.0, 1.0]), torch.tensor([5.0, 6.0, 1.0, 1.0]))
        tensor(5.)
    """
    g = box_gap(a, b)
    return torch.hypot(g[..., 0], g[..., 1])


def boxes_overlap(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """Do the boxes overlap or touch (``|dc| <= h_a + h_b`` on both axes)? Bool ``[...]``.

    Args:
        a: ``[..., 4]`` boxes ``(x, y, hx, hy)``.
        b: ``[..., 4]`` boxes, broadcastable against ``a``.

    Examples:
        >>> boxes_overlap(torch.tensor([0.0, 0.0, 1.0, 1.0]), torch.tensor([2.0, 2.0, 1.0, 1.0]))  # corners touch
        tensor(True)
    """
    return ((a[..., :2] - b[..., :2]).abs() <= (a[..., 2:4] + b[..., 2:4])).all(dim=-1)


def box_corners(box: torch.Tensor) -> torch.Tensor:
    """The four corners ``[..., 4, 2]`` of boxes, in the order left-up, left-down, right-up, right-down.

    Left is ``x - hx``, up is ``y + hy`` (table metres: +y is up in the top camera's picture).

    Args:
        box: ``[..., 4]`` boxes ``(x, y, hx, hy)``.

    Examples:
        >>> box_corners(torch.tensor([1.0, 2.0, 0.5, 0.25]))
        tensor([[0.5000, 2.2500],
                [0.5000, 1.7500],
                [1.5000, 2.2500],
                [1.5000, 1.7500]])
    """
    sx = box.new_tensor([-1.0, -1.0, 1.0, 1.0])
    sy = box.new_tensor([1.0, -1.0, 1.0, -1.0])
    x = box[..., 0:1] + sx * box[..., 2:3]
    y = box[..., 1:2] + sy * box[..., 3:4]
    return torch.stack([x, y], dim=-1)


def corner_distances(point: torch.Tensor, box: torch.Tensor) -> torch.Tensor:
    """Euclidean distances ``[..., 4]`` from points to the corners of boxes (order as :func:`box_corners`).

    Args:
        point: ``[..., 2]`` points ``(x, y)``.
        box: ``[..., 4]`` boxes, broadcastable against ``point`` (without its last axis).

    Examples:
        >>> corner_distances(torch.tensor([0.0, 0.0]), torch.tensor([4.0, 3.0, 1.0, 1.0]))
        tensor([5.0000, 3.6056, 6.4031, 5.3852])
    """
    d = box_corners(box) - point[..., None, :]
    return torch.hypot(d[..., 0], d[..., 1])


def bearing(origin: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """The angle ``atan2(target_y - origin_y, target_x - origin_x)`` in radians, in ``(-pi, pi]``, ``[...]``.

    Args:
        origin: ``[..., 2]`` points.
        target: ``[..., 2]`` points, broadcastable against ``origin``.

    Examples:
        >>> bearing(torch.tensor([1.0, 1.0]), torch.tensor([1.0, 3.0]))
        tensor(1.5708)
    """
    d = target[..., :2] - origin[..., :2]
    return torch.atan2(d[..., 1], d[..., 0])
