"""Distance graphs over the goal field and static obstacle regions for G-HGG / Bbox-HGG (paper Sec. V-C2, eq. 11-12).

Examples:
    >>> from bbhgg.graph import GridDistance, always_occupied_regions, UNREACHABLE
    >>> import numpy as np
    >>> seen = np.tile([[[0.0, 0.0, 0.5, 0.05]]], (3, 1, 1))  # a static wall observed over 3 steps
    >>> regions = always_occupied_regions(seen)
    >>> d = GridDistance((0.0, 0.0), (1.0, 1.0), regions.boxes, present=regions.present, grid_size=21)
    >>> float(d(np.array([0.0, 0.0]), np.array([0.5, 0.5]))) == UNREACHABLE  # (0, 0) is inside the wall
    True
"""
from __future__ import annotations

from bbhgg.graph.distance import UNREACHABLE, EuclideanDistance, GoalDistance, GridDistance
from bbhgg.graph.regions import ObstacleRegions, always_occupied_regions, obstacle_regions, union_hull_regions

__all__ = [
    "UNREACHABLE",
    "GoalDistance",
    "GridDistance",
    "EuclideanDistance",
    "ObstacleRegions",
    "always_occupied_regions",
    "union_hull_regions",
    "obstacle_regions",
]
