"""Vectorised helpers over batches of envs (numpy): Euler angles, triangle waves, box overlap."""
from __future__ import annotations

import numpy as np

__all__ = ["mat2euler", "triangle_wave", "boxes_overlap", "quat_normalize"]

_EPS4 = np.finfo(np.float64).eps * 4.0


def mat2euler(mat: np.ndarray) -> np.ndarray:
    """Rotation matrices ``[..., 3, 3]`` -> Euler angles ``[..., 3]``, as gymnasium-robotics' ``rotations.mat2euler``."""
    cy = np.sqrt(mat[..., 2, 2] ** 2 + mat[..., 1, 2] ** 2)
    cond = cy > _EPS4
    euler = np.empty(mat.shape[:-1], dtype=np.float64)
    euler[..., 2] = np.where(cond, -np.arctan2(mat[..., 0, 1], mat[..., 0, 0]), -np.arctan2(-mat[..., 1, 0], mat[..., 1, 1]))
    euler[..., 1] = -np.arctan2(-mat[..., 0, 2], cy)
    euler[..., 0] = np.where(cond, -np.arctan2(mat[..., 1, 2], mat[..., 2, 2]), 0.0)
    return euler


def triangle_wave(s: np.ndarray, width: np.ndarray) -> np.ndarray:
    """Fold a path coordinate ``s`` onto ``[0, width]``: 0 -> 0, width -> width, 2 width -> 0, linear between."""
    m = np.mod(s, 2.0 * width)
    return width - np.abs(m - width)


def boxes_overlap(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Axis-aligned 2-D boxes ``(x, y, hx, hy)``: do they overlap or touch? Broadcasts over leading axes."""
    gap = np.abs(a[..., :2] - b[..., :2]) - (a[..., 2:4] + b[..., 2:4])
    return np.all(gap <= 0.0, axis=-1)


def quat_normalize(q: np.ndarray) -> np.ndarray:
    return q / np.linalg.norm(q, axis=-1, keepdims=True)
