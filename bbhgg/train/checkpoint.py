"""Atomic, checked, pickle-free checkpoints: a run folder keeps ``<tag>-<step>/`` folders and ``<tag>`` pointers.

A checkpoint folder (``latest-000012``, ``best-000010``, ``reached-000007``) holds::

    manifest.json        written last: {"format", "step", "tag", "files": {path: {"sha256", "size"}}}
    state.json           the state's structure (bbhgg.serialization: no pickle)
    state.safetensors    the state's tensors (moved to the CPU)
    <extra>/...          what the ``extra_dirs`` writers put there (``replay/``: the replay buffer's chunks)

It is written under ``.tmp-<tag>-<step>``; every file and folder is fsynced, then the manifest, then the folder is
renamed and only then the pointer file ``<tag>`` (one line: the folder's name) is replaced. At load every file is
checked against the manifest (size and SHA-256; a missing, extra, linked or pickle file is refused, and so is a
pointer naming anything but a ``<tag>-<step>`` folder of the run folder), the network weights must be finite, and a
checkpoint that fails falls back to the previous one with one warning line naming the file and the reason.
"""
from __future__ import annotations

import errno as _errno
import json
import os
import re
import shutil
import warnings
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

import torch

from bbhgg.serialization import fsync_dir, read_state, sha256_of, write_bytes_synced, write_state

__all__ = ["save_checkpoint", "load_checkpoint", "CheckpointError", "CheckpointWarning", "list_checkpoints",
           "verify_checkpoint", "write_manifest", "MANIFEST"]

#: The manifest's file name in a checkpoint folder.
MANIFEST = "manifest.json"
_FORMAT = "bbhgg-checkpoint-1"
_TAG = re.compile(r"^[A-Za-z][A-Za-z_]*$")
_FOLDER = re.compile(r"^([A-Za-z][A-Za-z_]*)-(\d{6,})$")
_PICKLE_SUFFIXES = (".pkl", ".pickle", ".pt", ".pth", ".bin", ".npy", ".npz", ".ckpt")
#: Top-level state entries whose floating-point tensors must be finite (network weights, optimiser moments).
FINITE_KEYS = ("loss", "opt_actor", "opt_critic", "actor_average")


class CheckpointError(RuntimeError):
    """A checkpoint that cannot be used (missing, truncated, corrupt, or from another config), or cannot be written."""


class CheckpointWarning(UserWarning):
    """One checkpoint was rejected at load and an older one is tried (the message names the file and why)."""


def _io_error(what: str, e: OSError) -> CheckpointError:
    name = _errno.errorcode.get(e.errno, str(e.errno)) if e.errno is not None else "?"
    where = f" ({e.filename})" if e.filename else ""
    return CheckpointError(f"{what}: {e.strerror or e} [errno {e.errno} {name}]{where}")


def _fsync_tree(root: Path) -> None:
    for dirpath, _dirs, _files in os.walk(root, topdown=False):
        fsync_dir(dirpath)


def save_checkpoint(run_dir: str | Path, step: int, state: dict[str, Any], *,
                    extra_dirs: dict[str, Callable[[Path], dict[str, str] | None]] | None = None,
                    keep: int = 2, tag: str = "latest") -> Path:
    """Write ``state`` as checkpoint ``<tag>-<step>`` of ``run_dir`` and point ``tag`` at it.

    A kill at any moment leaves the previous checkpoint intact and pointed to; an I/O error (a full disk) raises
    one :class:`CheckpointError` naming the path and errno, removes the temporary folder and leaves the pointer
    and every older checkpoint as they were.

    Args:
        run_dir: the run folder.
        step: a monotone counter (e.g. the cycle), used in the folder name.
        state: nested dicts / lists / tuples of numbers, strings, ``None``, tensors (any device) and numpy arrays.

    Keyword Args:
        extra_dirs (dict, optional): ``{name: writer(path)}`` writers of extra content (e.g. the replay buffer's
            :meth:`~bbhgg.replay.HindsightReplayBuffer.save_to`) into sub-folders of the checkpoint. A writer may
            return ``{relative path: SHA-256}`` of files whose digest it knows (hard-linked chunks), so they are
            not read again; every other file is hashed here.
        keep (int): checkpoint folders of ``tag`` kept: this one and the ``keep - 1`` newest older ones; folders
            of a higher step (another run's) are never deleted. Defaults to 2.
        tag (str): the pointer name (``latest``, ``best``, ``reached``). Defaults to ``"latest"``.

    Returns:
        The checkpoint folder.

    Raises:
        CheckpointError: the checkpoint could not be written (the cause, path and errno in the message).

    Examples:
        >>> import tempfile
        >>> run = Path(tempfile.mkdtemp())
        >>> save_checkpoint(run, 1, {"w": torch.ones(2), "counters": {"cycle": 1}}).name
        'latest-000001'
        >>> state, folder = load_checkpoint(run)
        >>> state["counters"], (run / "latest").read_text().strip()
        ({'cycle': 1}, 'latest-000001')
    """
    if not _TAG.match(tag):
        raise ValueError(f"a checkpoint tag is letters and underscores, got {tag!r}")
    if keep < 1:
        raise ValueError(f"keep must be >= 1, got {keep}")
    run_dir = Path(run_dir)
    final = run_dir / f"{tag}-{step:06d}"
    tmp = run_dir / f".tmp-{tag}-{step:06d}"
    committed = False
    try:
        run_dir.mkdir(parents=True, exist_ok=True)
        shutil.rmtree(tmp, ignore_errors=True)
        tmp.mkdir()
        known = write_state(tmp, state)
        for name, writer in (extra_dirs or {}).items():
            (tmp / name).mkdir()
            digests = writer(tmp / name)
            for rel, sha in (digests.items() if isinstance(digests, dict) else ()):
                known[f"{name}/{rel}"] = sha
        write_manifest(tmp, {"format": _FORMAT, "tag": tag, "step": int(step)}, known)
        if final.exists():                      # a step redone after a kill between rename and pointer
            shutil.rmtree(final)
        os.replace(tmp, final)
        committed = True
        fsync_dir(run_dir)
        pointer_tmp = run_dir / f".{tag}.tmp"
        pointer_tmp.unlink(missing_ok=True)
        write_bytes_synced(pointer_tmp, (final.name + "\n").encode())
        os.replace(pointer_tmp, run_dir / tag)
        fsync_dir(run_dir)
    except OSError as e:
        raise _io_error(f"cannot write checkpoint {final}", e) from None
    finally:
        if not committed:
            shutil.rmtree(tmp, ignore_errors=True)
    older = [c for c in list_checkpoints(run_dir, tag) if _step(c) < step]
    for old in older[:max(0, len(older) - (keep - 1))]:
        shutil.rmtree(old, ignore_errors=True)
    return final


def write_manifest(folder: str | Path, header: dict[str, Any], known: dict[str, str] | None = None) -> dict:
    """Hash every file under ``folder`` and write ``manifest.json`` last: ``{**header, "files": {path: {"sha256",
    "size"}}}``; every file and folder is fsynced first, the manifest and the folder after.

    What :func:`save_checkpoint` writes into a checkpoint, and what a policy export (:mod:`bbhgg.train.shipped`)
    writes into its folder; :func:`verify_checkpoint` checks it.

    Args:
        folder: the folder, complete but for its manifest.
        header: the manifest's other fields, ``"format"`` among them.
        known: ``{relative path: SHA-256}`` of files whose digest is already known (not read again).

    Returns:
        The manifest.

    Raises:
        CheckpointError: a symbolic link in ``folder``.
        OSError: a file cannot be read, or the manifest cannot be written.

    Examples:
        >>> import tempfile
        >>> d = Path(tempfile.mkdtemp())
        >>> _ = (d / "a.json").write_text("{}")
        >>> write_manifest(d, {"format": "demo-1"})["files"]["a.json"]["size"]
        2
        >>> verify_checkpoint(d, fmt="demo-1")["format"]
        'demo-1'
    """
    folder = Path(folder)
    known = known or {}
    files = {}
    for path in sorted(p for p in folder.rglob("*") if not p.is_dir() or p.is_symlink()):
        rel = path.relative_to(folder).as_posix()
        if path.is_symlink():
            raise CheckpointError(f"a symbolic link {path} in {folder}, refused")
        files[rel] = {"sha256": known.get(rel) or sha256_of(path), "size": path.stat().st_size}
    _fsync_tree(folder)
    manifest = {**header, "files": files}
    write_bytes_synced(folder / MANIFEST, json.dumps(manifest, indent=1).encode())
    fsync_dir(folder)
    return manifest


def _step(folder: Path) -> int:
    return int(_FOLDER.match(folder.name).group(2))


def replay_dirs(buffer, run_dir: str | Path, tag: str = "latest") -> dict[str, Callable[[Path], Any]]:
    """``extra_dirs`` for :func:`save_checkpoint` that store ``buffer`` (a
    :class:`~bbhgg.replay.HindsightReplayBuffer`) in the checkpoint's ``replay/`` folder: its new rows only, the
    older chunks hard-linked from the ``tag`` checkpoints of ``run_dir`` still there."""
    import functools

    return {"replay": functools.partial(buffer.save_to, link_from=[c / "replay" for c in list_checkpoints(run_dir, tag)])}


def list_checkpoints(run_dir: str | Path, tag: str = "latest") -> list[Path]:
    """Checkpoint folders ``<tag>-<step>`` of ``run_dir`` (plain folders, no links), oldest (lowest step) first.

    Examples:
        >>> import tempfile
        >>> run = Path(tempfile.mkdtemp())
        >>> for s in (9, 10):
        ...     _ = save_checkpoint(run, s, {"s": s})
        >>> [p.name for p in list_checkpoints(run)]
        ['latest-000009', 'latest-000010']
    """
    run_dir = Path(run_dir)
    if not run_dir.is_dir():
        return []
    out = []
    for p in run_dir.iterdir():
        m = _FOLDER.match(p.name)
        if m and m.group(1) == tag and p.is_dir() and not p.is_symlink():
            out.append(p)
    return sorted(out, key=_step)


def verify_checkpoint(folder: str | Path, *, fmt: str = _FORMAT) -> dict:
    """Check every file of a checkpoint folder (or of another folder with a :func:`write_manifest` manifest of
    format ``fmt``) against its manifest.

    Returns:
        The manifest.

    Raises:
        CheckpointError: the first problem found, naming the file: no or an unparsable manifest, a file missing,
            of another size or SHA-256, a file not in the manifest (a pickle file called so), a symbolic link.
    """
    folder = Path(folder)
    if folder.is_symlink() or not folder.is_dir():
        raise CheckpointError(f"{folder.name}: not a plain folder")
    mpath = folder / MANIFEST
    if not mpath.is_file():
        if (folder / "state.pt").exists():
            raise CheckpointError(f"{folder.name}/state.pt: the pickle-based format of older bbhgg versions and is "
                                  f"never loaded; start the run again (resume=false) or use an older bbhgg")
        raise CheckpointError(f"{folder.name}/{MANIFEST}: missing (a checkpoint whose write did not finish)")
    try:
        manifest = json.loads(mpath.read_bytes())
        files = manifest["files"]
        if manifest.get("format") != fmt or not isinstance(files, dict):
            raise ValueError(f"not a {fmt} manifest")
        for rel, entry in files.items():
            if (not isinstance(rel, str) or rel.startswith("/") or ".." in rel.split("/") or rel == MANIFEST
                    or not isinstance(entry.get("sha256"), str) or not isinstance(entry.get("size"), int)):
                raise ValueError(f"bad entry {rel!r}")
    except (ValueError, KeyError, TypeError, AttributeError, UnicodeDecodeError) as e:
        raise CheckpointError(f"{folder.name}/{MANIFEST} is unparsable: {e}") from None
    present = set()
    for path in folder.rglob("*"):
        rel = path.relative_to(folder).as_posix()
        if path.is_symlink():
            raise CheckpointError(f"{folder.name}/{rel}: a symbolic link, refused")
        if path.is_dir() or rel == MANIFEST:
            continue
        present.add(rel)
        if rel not in files:
            kind = ("a pickle file, refused (never unpickled)" if path.suffix.lower() in _PICKLE_SUFFIXES
                    or _looks_pickled(path) else "a file not in the manifest, refused")
            raise CheckpointError(f"{folder.name}/{rel}: {kind}")
    for rel, entry in files.items():
        path = folder / rel
        if rel not in present:
            raise CheckpointError(f"{folder.name}/{rel}: missing")
        size = path.stat().st_size
        if size != entry["size"]:
            raise CheckpointError(f"{folder.name}/{rel}: {size} bytes, the manifest says {entry['size']} (truncated "
                                  f"or changed)")
        if sha256_of(path) != entry["sha256"]:
            raise CheckpointError(f"{folder.name}/{rel}: SHA-256 differs from the manifest's (corrupt or changed)")
    return manifest


def _looks_pickled(path: Path) -> bool:
    with open(path, "rb") as f:
        head = f.read(2)
    return len(head) == 2 and head[0] == 0x80 and head[1] <= 5          # a pickle protocol 2-5 opcode


def _check_finite(state: dict, keys: Iterable[str]) -> None:
    def walk(x, where):
        if isinstance(x, torch.Tensor):
            if x.is_floating_point() and not bool(torch.isfinite(x).all()):
                raise CheckpointError(f"{where} holds non-finite values (NaN or inf)")
        elif isinstance(x, dict):
            for k, v in x.items():
                walk(v, f"{where}.{k}")
        elif isinstance(x, (list, tuple)):
            for i, v in enumerate(x):
                walk(v, f"{where}[{i}]")

    for k in keys:
        if isinstance(state, dict) and k in state:
            walk(state[k], k)


def _load_one(folder: Path, finite: Iterable[str]) -> dict:
    verify_checkpoint(folder)
    try:
        state = read_state(folder)
    except (ValueError, OSError) as e:
        raise CheckpointError(f"{folder.name}: {e}") from None
    if not isinstance(state, dict):
        raise CheckpointError(f"{folder.name}/state.json: not a dict state")
    try:
        _check_finite(state, finite)
    except CheckpointError as e:
        raise CheckpointError(f"{folder.name}/state.safetensors: {e}") from None
    return state


def _pointed(run_dir: Path, tag: str) -> tuple[Path | None, str | None]:
    """The folder the pointer ``tag`` names, or ``(None, why not)``."""
    pointer = run_dir / tag
    if pointer.is_symlink():
        return None, f"the pointer {tag} is a symbolic link, refused"
    try:
        text = pointer.read_text().strip()
    except (OSError, UnicodeDecodeError) as e:
        return None, f"the pointer {tag} is unreadable: {e}"
    m = _FOLDER.match(text)
    if not m or m.group(1) != tag:
        return None, f"the pointer {tag} names {text[:80]!r}, not a {tag}-<step> folder of the run folder; refused"
    target = run_dir / text
    if target.is_symlink() or not target.is_dir():
        return None, f"the pointer {tag} names {text}, which is not a plain folder of the run folder"
    return target, None


def load_checkpoint(run_dir: str | Path, tag: str = "latest", *,
                    finite: Iterable[str] = FINITE_KEYS) -> tuple[dict[str, Any], Path]:
    """Load the checkpoint ``tag`` points at; if it fails its checks, fall back to the newest intact older one.

    Each rejected checkpoint gives one :class:`CheckpointWarning` line naming the file and the reason. ``tag`` may
    also name one checkpoint folder (``best-000092``): that one is loaded, with no fallback. Nothing is unpickled:
    tensors come from safetensors files, on the CPU whatever device they were saved from.

    Args:
        run_dir: the run folder.
        tag (str): a pointer (``latest``, ``best``, ``reached``) or a checkpoint folder's name.

    Keyword Args:
        finite (iterable of str): top-level state entries whose floating-point tensors must be finite.
            Defaults to :data:`FINITE_KEYS`.

    Returns:
        ``(state, folder)``.

    Raises:
        CheckpointError: if there is no checkpoint, or none is intact (with every reason).

    Examples:
        >>> import tempfile
        >>> run = Path(tempfile.mkdtemp())
        >>> for s in (1, 2):
        ...     _ = save_checkpoint(run, s, {"s": s})
        >>> _ = (run / "latest-000002" / "state.json").write_text("{}")        # damaged
        >>> with warnings.catch_warnings(record=True) as w:
        ...     warnings.simplefilter("always")
        ...     state, folder = load_checkpoint(run)
        >>> state["s"], folder.name, "state.json" in str(w[0].message)
        (1, 'latest-000001', True)
    """
    run_dir = Path(run_dir)
    m = _FOLDER.match(tag)
    if m:                                   # one folder, no fallback
        folder = run_dir / tag
        if not folder.exists():
            raise CheckpointError(f"no checkpoint {tag} in {run_dir}")
        return _load_one(folder, finite), folder
    if not _TAG.match(tag):
        raise CheckpointError(f"{tag!r} is neither a checkpoint tag (latest, best, reached) nor a <tag>-<step> "
                              f"folder name")
    candidates = list_checkpoints(run_dir, tag)
    errors = []
    pointer = run_dir / tag
    if pointer.exists() or pointer.is_symlink():
        target, why = _pointed(run_dir, tag)
        if target is None:
            errors.append(why)
            warnings.warn(f"{run_dir}: {why}; trying the other {tag} checkpoints", CheckpointWarning, stacklevel=2)
        else:                               # the pointed one, then older ones (never a newer one of another run)
            candidates = [c for c in candidates if _step(c) < _step(target)] + [target]
    elif candidates:                        # a kill between a first checkpoint's rename and its pointer, or deleted
        warnings.warn(f"{run_dir}: the pointer {tag} is missing; trying the {tag} checkpoints from the newest",
                      CheckpointWarning, stacklevel=2)
    if not candidates:
        raise CheckpointError(f"no {tag!r} checkpoint in {run_dir}" + (f" ({errors[0]})" if errors else ""))
    for i, folder in enumerate(reversed(candidates)):
        try:
            return _load_one(folder, finite), folder
        except CheckpointError as e:
            errors.append(str(e))
            if i + 1 < len(candidates):
                warnings.warn(f"{run_dir}: checkpoint rejected: {e}; falling back to an older one",
                              CheckpointWarning, stacklevel=2)
    raise CheckpointError(f"no intact {tag!r} checkpoint in {run_dir}:\n  " + "\n  ".join(errors))
