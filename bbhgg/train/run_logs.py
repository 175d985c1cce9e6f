"""Reading run folders back: which folders are runs, and a logged scalar as ``{cycle: value}``.

A run folder is what ``recipes/train.py`` writes (``config.json`` and TorchRL's CSV logs under ``log/scalars/``),
live under ``runs/`` or archived under ``results/`` (``recipes/archive_runs.py``). The plot, archive and summary recipes read through here.

Examples:
    >>> import tempfile, pathlib
    >>> run = pathlib.Path(tempfile.mkdtemp()) / "FetchPush" / "her" / "seed0"
    >>> (run / "log" / "scalars" / "test").mkdir(parents=True)
    >>> _ = (run / "config.json").write_text("{}")
    >>> _ = (run / "log" / "scalars" / "test" / "success.csv").write_text("1,0.5\\n2,0.25\\n2,0.75\\n")
    >>> run_folders(run.parents[2]) == [run], read_scalar(run, "test/success")
    (True, {1: 0.5, 2: 0.75})
"""
from __future__ import annotations

import csv
from pathlib import Path

__all__ = ["run_folders", "read_scalar"]


def run_folders(*roots: str | Path) -> list[Path]:
    """The run folders at or below ``roots`` (a ``config.json`` beside a ``log/scalars/`` folder), sorted."""
    return sorted({c.parent for root in roots for c in Path(root).rglob("config.json")
                   if (c.parent / "log" / "scalars").is_dir()})


def read_scalar(run: str | Path, name: str) -> dict[int, float]:
    """``{cycle: value}`` of the scalar ``name`` (e.g. ``"test/success"``); empty if it was never logged. Where a
    resumed run logged a cycle twice, the last row wins."""
    path = Path(run) / "log" / "scalars" / f"{name}.csv"
    if not path.exists():
        return {}
    with path.open() as f:
        return {int(float(r[0])): float(r[1]) for r in csv.reader(f) if r}
