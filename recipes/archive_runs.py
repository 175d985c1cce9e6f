"""Copy the small, plottable part of run folders into the repo (configs, CSV logs, evaluations; no checkpoints).

Run folders (``config.json`` + ``log/scalars/``, as ``recipes/train.py`` writes them) live under the git-ignored
``runs/``; their checkpoints are tens of MB. This copies, for every run folder below ``src``, its ``config.json``,
``starts.jsonl`` (each start's machine and versions), ``log/scalars/**/*.csv`` and ``eval-*.json`` to the same
relative path below ``dst``, so that ``recipes/plot.py runs=[<dst>]`` redraws the figures from what is committed::

    python recipes/archive_runs.py runs/FetchMovingObstacle/bbox_hgg_ramp20 --dst results/runs

Files already in ``dst`` are overwritten (a resumed run's log grows); nothing in ``src`` is changed.
"""
from __future__ import annotations

import argparse
import shutil
from pathlib import Path

from bbhgg.train.run_logs import run_folders

PATTERNS = ("config.json", "starts.jsonl", "eval-*.json", "log/scalars/**/*.csv")


def archive(src: Path, dst: Path, root: Path) -> list[Path]:
    """Copy each run folder's small files below ``src`` to ``dst / <path relative to root>``; returns the copies."""
    src, root = src.resolve(), root.resolve()
    if not src.is_relative_to(root):
        raise ValueError(f"{src} is not below {root} (--root): its runs' paths below {dst} would be undefined")
    copied = []
    for run in run_folders(src):
        target = dst / run.relative_to(root)
        for pattern in PATTERNS:
            for f in sorted(run.glob(pattern)):
                out = target / f.relative_to(run)
                out.parent.mkdir(parents=True, exist_ok=True)
                shutil.copy2(f, out)
                copied.append(out)
    return copied


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("src", nargs="+", type=Path, help="run folders or folders holding them")
    ap.add_argument("--dst", type=Path, default=Path("results/runs"))
    ap.add_argument("--root", type=Path, default=Path("runs"), help="the src paths are kept relative to this")
    args = ap.parse_args()
    for src in args.src:
        if not src.exists():
            raise SystemExit(f"{src}: no such folder")
        try:
            copied = archive(src, args.dst, args.root)
        except ValueError as e:
            raise SystemExit(str(e)) from None
        size = sum(f.stat().st_size for f in copied)
        print(f"{src}: {len({f.parent for f in copied if f.name == 'config.json'})} runs, {len(copied)} files, "
              f"{size / 1024:.0f} KiB -> {args.dst}")


if __name__ == "__main__":
    main()
