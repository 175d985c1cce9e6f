"""Atomic checkpoints: a run folder keeps ``ckpt-<n>/`` folders and a ``latest`` pointer written last."""
from __future__ import annotations

import os
import shutil
from pathlib import Path
from typing import Any

import torch

__all__ = ["save_checkpoint", "load_checkpoint", "CheckpointError", "list_checkpoints"]


class CheckpointError(RuntimeError):
    """A checkpoint that cannot be used (missing, truncated, corrupt, or from another config)."""


def _fsync_dir(path: Path) -> None:
    try:
        fd = os.open(path, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)
    except OSError:  # pragma: no cover - some file systems refuse directory fsync
        pass


def save_checkpoint(run_dir: str | Path, step: int, state: dict[str, Any], *, extra_dirs: dict | None = None,
                    keep: int = 2, tag: str = "latest") -> Path:
    """Write ``state`` (a ``torch.save``-able dict) as checkpoint ``step`` and point ``tag`` at it.

    The folder is written under a temporary name, fsync'ed, renamed, and only then the small pointer file is
    replaced (``os.replace``), so a kill at any moment leaves the previous checkpoint intact and pointed to.

    Args:
        run_dir: the run folder.
        step: a monotone counter (e.g. the cycle), used in the folder name.
        state: what to save.

    Keyword Args:
        extra_dirs (dict, optional): ``{name: callable(path)}`` writers of extra content (e.g. the replay buffer's
            ``dumps``) into sub-folders of the checkpoint.
        keep (int): checkpoint folders kept for ``tag`` (older ones are deleted). Defaults to 2.
        tag (str): the pointer name (``latest``, ``best``). Defaults to ``"latest"``.

    Returns:
        The checkpoint folder.
    """
    run_dir = Path(run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    final = run_dir / f"{tag}-{step:06d}"
    tmp = run_dir / f".tmp-{tag}-{step:06d}"
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir()
    with open(tmp / "state.pt", "wb") as f:
        torch.save(state, f)
        f.flush()
        os.fsync(f.fileno())
    for name, writer in (extra_dirs or {}).items():
        (tmp / name).mkdir()
        writer(tmp / name)
    _fsync_dir(tmp)
    shutil.rmtree(final, ignore_errors=True)
    os.replace(tmp, final)
    pointer_tmp = run_dir / f".{tag}.tmp"
    pointer_tmp.write_text(final.name + "\n")
    os.replace(pointer_tmp, run_dir / tag)
    _fsync_dir(run_dir)
    for old in list_checkpoints(run_dir, tag)[:-keep]:
        shutil.rmtree(old, ignore_errors=True)
    return final


def list_checkpoints(run_dir: str | Path, tag: str = "latest") -> list[Path]:
    """Checkpoint folders of ``tag``, oldest first."""
    return sorted(Path(run_dir).glob(f"{tag}-[0-9]*"))


def load_checkpoint(run_dir: str | Path, tag: str = "latest") -> tuple[dict[str, Any], Path]:
    """Load the checkpoint ``tag`` points at; if it is unreadable, fall back to the newest readable older one.

    ``tag`` may also name one checkpoint folder (``best-000092``): that one is loaded, with no fallback.

    Returns:
        ``(state, folder)``.

    Raises:
        CheckpointError: if there is no checkpoint, or none can be read (with the reasons).
    """
    run_dir = Path(run_dir)
    pointer = run_dir / tag
    if pointer.is_dir():                    # a folder, not a pointer
        try:
            return torch.load(pointer / "state.pt", weights_only=True), pointer
        except Exception as e:  # noqa: BLE001
            raise CheckpointError(f"checkpoint {pointer} cannot be read: {type(e).__name__}: {e}") from None
    candidates = list_checkpoints(run_dir, tag)
    if pointer.exists():
        target = run_dir / pointer.read_text().strip()
        candidates = [c for c in candidates if c != target] + [target]
    if not candidates:
        raise CheckpointError(f"no {tag!r} checkpoint in {run_dir}")
    errors = []
    for folder in reversed(candidates):
        try:
            state = torch.load(folder / "state.pt", weights_only=True)
            return state, folder
        except Exception as e:  # noqa: BLE001 - any unreadable file is a reason to fall back
            errors.append(f"{folder.name}: {type(e).__name__}: {e}")
    raise CheckpointError(f"no readable {tag!r} checkpoint in {run_dir}:\n  " + "\n  ".join(errors))
