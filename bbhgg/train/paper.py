"""The paper's Bbox-HGG test success (paper Sec. VI-B, Fig. 9), to draw and compare ours against, and a test of a result
against such a line.

Each entry is ``(value, relation)`` per tolerance N: ``"~"`` read off the figure, ``">="`` / ``">"`` a bound.

Examples:
    >>> PAPER_BBOX_HGG["FetchMovingObstacle"][0]
    (0.8, '>=')
    >>> meets_line({"success_N0": 0.82, "success_N2": 0.95, "success_N4": 0.95}, PAPER_BBOX_HGG["FetchMovingObstacle"])
    True
"""
from __future__ import annotations

from collections.abc import Mapping, Sequence

__all__ = ["PAPER_BBOX_HGG", "meets_line", "reach_line"]

#: task -> {N: (value, relation)} for N in 0, 2, 4
PAPER_BBOX_HGG: dict[str, dict[int, tuple[float, str]]] = {
    "FetchMovingObstacle": {0: (0.80, ">="), 2: (0.90, ">"), 4: (0.90, ">")},
    "FetchMovingCom": {0: (0.40, "~"), 2: (0.80, "~"), 4: (0.80, "~")},
    "FetchDoubleObstacle": {0: (0.60, "~"), 2: (0.80, ">"), 4: (0.80, ">")},
    "FetchSlideObstacle": {0: (0.30, "~"), 2: (0.30, "~"), 4: (0.30, "~")},
}


def meets_line(result: Mapping[str, float], line: Mapping[int, tuple[float, str]]) -> bool:
    """Does a test result (``success_N<k>`` per tolerance, as :func:`bbhgg.train.evaluate` returns) meet a line?

    ``">"`` is strict; ``">="`` and ``"~"`` (a value read off the paper's figure) are met from the value up.

    Examples:
        >>> meets_line({"success_N0": 0.8, "success_N2": 0.9}, {0: (0.8, ">="), 2: (0.9, ">")})
        False
        >>> meets_line({"success_N0": 0.4}, {0: (0.4, "~")})
        True
    """
    for n, (value, relation) in line.items():
        got = float(result[f"success_N{n}"])
        if relation not in (">", ">=", "~"):
            raise ValueError(f"unknown relation {relation!r} at N = {n}")
        if got < value - 1e-9 or (relation == ">" and got <= value + 1e-9):
            return False
    return True


def reach_line(task: str, values: Sequence[float] | None = None,
               tolerances: Sequence[int] = (0, 2, 4)) -> dict[int, tuple[float, str]] | None:
    """The line a run's tests are held against: ``values`` (one per tolerance, met from the value up) if given,
    else the paper's Bbox-HGG line for ``task`` (None for a task the paper has no line for, e.g. FetchPush).

    Examples:
        >>> reach_line("FetchPush") is None, reach_line("FetchPush", [0.5, 0.9, 0.9])[2]
        (True, (0.9, '>='))
        >>> reach_line("FetchDoubleObstacle")[2]
        (0.8, '>')
    """
    if values is None:
        return PAPER_BBOX_HGG.get(task)
    if len(values) != len(tolerances):
        raise ValueError(f"a line needs one value per tolerance N in {tuple(tolerances)}, got {list(values)}")
    return {n: (float(v), ">=") for n, v in zip(tolerances, values)}
