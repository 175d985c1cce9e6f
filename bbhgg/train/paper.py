"""The paper's Bbox-HGG test success (Fig. 9, SPEC §7), to draw and compare ours against.

Each entry is ``(value, relation)`` per tolerance N: ``"~"`` read off the figure, ``">="`` / ``">"`` a bound.

Examples:
    >>> PAPER_BBOX_HGG["FetchMovingObstacle"][0]
    (0.8, '>=')
"""
from __future__ import annotations

__all__ = ["PAPER_BBOX_HGG"]

#: task -> {N: (value, relation)} for N in 0, 2, 4
PAPER_BBOX_HGG: dict[str, dict[int, tuple[float, str]]] = {
    "FetchMovingObstacle": {0: (0.80, ">="), 2: (0.90, ">"), 4: (0.90, ">")},
    "FetchMovingCom": {0: (0.40, "~"), 2: (0.80, "~"), 4: (0.80, "~")},
    "FetchDoubleObstacle": {0: (0.60, "~"), 2: (0.80, ">"), 4: (0.80, ">")},
    "FetchSlideObstacle": {0: (0.30, "~"), 2: (0.30, "~"), 4: (0.30, "~")},
}

