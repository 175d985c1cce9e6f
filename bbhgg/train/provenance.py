"""Where and with what a run ran: one JSON line per start of ``recipes/train.py`` in ``<run_dir>/starts.jsonl``.

A run repeats bit for bit on one CPU type with one software stack, so that a resume or a fork continues exactly
the run it comes from. Across CPU types it does not: torch dispatches its CPU kernels by the CPU's vector
width (``torch.backends.cpu.get_cpu_capability()``, e.g. ``AVX2`` on this project's AMD EPYC draw), and the first
update of FetchMovingObstacle seed 1 logged ``loss/loss_value`` 0.023910 on the Xeon (AVX-512) draw against
0.023954 on the AMD EPYC draw, with the same code; the two runs' train success parts from cycle 3
(docs/development.md). So every start (new, resumed, forked) appends what it ran on: the CPU model and the vector
width torch uses, the cores, the package versions and the git commit of the code.

Example:
    >>> import tempfile
    >>> from pathlib import Path
    >>> run = Path(tempfile.mkdtemp())
    >>> rec = record_start(run, start="new", cycle=0, argv=["task=FetchPush"])
    >>> [r["start"] for r in read_starts(run)], rec["cycle"], sorted(rec["versions"])[:2]
    (['new'], 0, ['bbhgg', 'mujoco'])
    >>> machine_label(rec) == f"{rec['cpu']} ({rec['cpu_capability']})"
    True
"""
from __future__ import annotations

import datetime
import json
import os
import platform
import subprocess
import sys
from importlib import metadata
from pathlib import Path

import torch

from bbhgg._precision import fast_dtype

__all__ = ["machine_record", "record_start", "read_starts", "machine_label", "STARTS_FILE"]

STARTS_FILE = "starts.jsonl"
PACKAGES = ("bbhgg", "mujoco", "numpy", "tensordict", "torch", "torchrl")


def _cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def _git(*args: str) -> str | None:
    try:
        p = subprocess.run(["git", "-C", str(Path(__file__).resolve().parent), *args], capture_output=True,
                           text=True, timeout=10)
    except (OSError, subprocess.SubprocessError):
        return None
    return p.stdout.strip() if p.returncode == 0 else None


def _version(pkg: str) -> str | None:
    try:
        return metadata.version(pkg)
    except metadata.PackageNotFoundError:
        return None


def machine_record() -> dict:
    """This process's machine and software: CPU model, torch's CPU capability and the precision ``"auto"`` gives on
    it (``fast_dtype``: ``"bfloat16"`` or ``"float32"``), cores, versions, git commit.

    ``git_commit`` / ``git_dirty`` are None where the package is not in a git checkout (an installed wheel);
    ``git_dirty`` is True when tracked files differ from the commit.
    """
    commit = _git("rev-parse", "HEAD")
    status = _git("status", "--porcelain", "--untracked-files=no") if commit else None
    return {
        "time": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
        "cpu": _cpu_model(),
        "cpu_capability": torch.backends.cpu.get_cpu_capability(),
        "fast_dtype": str(fast_dtype()).removeprefix("torch."),   # what precision "auto" gives here (bbhgg._precision)
        "cores": os.cpu_count(),
        "torch_threads": torch.get_num_threads(),
        "python": platform.python_version(),
        "versions": {p: _version(p) for p in PACKAGES},
        "git_commit": commit,
        "git_dirty": None if status is None else bool(status),
    }


def record_start(run_dir: str | Path, *, start: str, cycle: int, argv: list[str] | None = None) -> dict:
    """Append one start's record to ``<run_dir>/starts.jsonl`` and return it.

    Args:
        run_dir: the run folder (created if missing).
        start: ``"new"``, ``"resumed"`` or ``"forked"``.
        cycle: the cycle the start trains first (0 for a new run, the checkpoint's cycle otherwise).
        argv: the command's arguments; defaults to ``sys.argv[1:]``.
    """
    if start not in ("new", "resumed", "forked"):
        raise ValueError(f"start must be new, resumed or forked, not {start!r}")
    rec = {"start": start, "cycle": int(cycle), "argv": list(sys.argv[1:] if argv is None else argv),
           **machine_record()}
    run_dir = Path(run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    with open(run_dir / STARTS_FILE, "a") as f:
        f.write(json.dumps(rec) + "\n")
    return rec


def read_starts(run_dir: str | Path) -> list[dict]:
    """The start records of a run folder, oldest first (empty for a folder written before they existed)."""
    path = Path(run_dir) / STARTS_FILE
    if not path.exists():
        return []
    return [json.loads(line) for line in path.read_text().splitlines() if line.strip()]


def machine_label(rec: dict) -> str:
    """``"<cpu model> (<torch CPU capability>)"``: what decides whether two runs can repeat each other."""
    return f"{rec['cpu']} ({rec['cpu_capability']})"
