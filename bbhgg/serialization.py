"""Pickle-free files for run folders: nested state as JSON plus its tensors in one safetensors file.

Nothing here unpickles: JSON carries the structure (dicts with any scalar keys, lists, tuples, numbers, strings,
``None``), `safetensors <https://huggingface.co/docs/safetensors>`_ carries the tensors and numpy arrays, so a
file planted in a run folder can at worst be rejected, never run code. Every file is written with plain
``os.write`` calls (no memory maps: a full disk gives an ``OSError``, not a ``SIGBUS``) and fsynced, and its
SHA-256 is computed from the bytes written.
"""
from __future__ import annotations

import hashlib
import json
import math
import os
from pathlib import Path
from typing import Any

import numpy as np
import torch
from safetensors.torch import load as _st_load
from safetensors.torch import save as _st_save

__all__ = ["encode_tree", "decode_tree", "write_state", "read_state", "write_bytes_synced", "fsync_dir", "sha256_of"]

_FLOAT_TAGS = {"nan": math.nan, "inf": math.inf, "-inf": -math.inf}


def encode_tree(obj: Any) -> tuple[Any, dict[str, torch.Tensor]]:
    """Split a nested state into a JSON-able tree and its tensors (moved to the CPU; a CPU tensor that owns its
    storage is not copied: encode and save it before changing it).

    Dicts (any int / str / float / bool / None / tuple keys, order kept), lists, tuples, ints, floats (``nan`` and
    ``inf`` included), bools, ``None``, strings, tensors of any dtype and numpy arrays and scalars round-trip
    exactly through :func:`decode_tree`, types and dtypes included.

    Args:
        obj: the state.

    Returns:
        ``(tree, tensors)``: ``tree`` for :func:`json.dumps`, ``tensors`` for ``safetensors``.

    Raises:
        TypeError: an object of another type, naming where it is.

    Examples:
        >>> tree, tensors = encode_tree({"step": 3, "betas": (0.9, 0.99), 0: torch.ones(2, dtype=torch.int8)})
        >>> sorted(tensors), tensors["t0"].dtype
        (['t0'], torch.int8)
        >>> back = decode_tree(json.loads(json.dumps(tree)), tensors)
        >>> back["betas"], back[0]
        ((0.9, 0.99), tensor([1, 1], dtype=torch.int8))
    """
    tensors: dict[str, torch.Tensor] = {}
    storages: set[int] = set()              # the CPU storages already referenced by a tensor of ``tensors``

    def own(t: torch.Tensor) -> torch.Tensor:
        """``t`` on the CPU, contiguous, and alone on its storage: copied only where it is not (a view into a
        larger tensor, or a storage another saved tensor uses), since safetensors refuses shared storages and
        a whole state's tensors are copied once more by its encoder anyway."""
        t = t.detach().to("cpu").contiguous()
        storage = t.untyped_storage()
        ptr = storage.data_ptr()
        if ptr in storages or t.storage_offset() != 0 or storage.nbytes() != t.nbytes or t.numel() == 0:
            t = t.clone()
            ptr = t.untyped_storage().data_ptr()
        storages.add(ptr)
        return t

    def enc(x: Any, where: str) -> Any:
        if x is None or isinstance(x, (bool, str)):
            return x
        if isinstance(x, int):
            return x
        if isinstance(x, float):
            if math.isfinite(x):
                return x
            return {"@": "float", "v": "nan" if math.isnan(x) else ("inf" if x > 0 else "-inf")}
        if isinstance(x, torch.Tensor):
            name = f"t{len(tensors)}"
            tensors[name] = own(x)
            return {"@": "tensor", "v": name}
        if isinstance(x, np.ndarray):
            if x.dtype == object:
                raise TypeError(f"{where}: numpy arrays of objects cannot be saved")
            name = f"t{len(tensors)}"
            tensors[name] = own(torch.from_numpy(np.ascontiguousarray(x)))
            return {"@": "ndarray", "v": name, "dtype": x.dtype.str}
        if isinstance(x, np.generic):
            return {"@": "npscalar", "dtype": x.dtype.str, "v": enc(x.item(), where)}
        if isinstance(x, dict):
            return {"@": "dict", "v": [[enc(k, f"{where}[key]"), enc(v, f"{where}[{k!r}]")] for k, v in x.items()]}
        if isinstance(x, tuple):
            return {"@": "tuple", "v": [enc(v, f"{where}[{i}]") for i, v in enumerate(x)]}
        if isinstance(x, list):
            return {"@": "list", "v": [enc(v, f"{where}[{i}]") for i, v in enumerate(x)]}
        raise TypeError(f"{where}: a {type(x).__name__} cannot be saved (only dicts, lists, tuples, numbers, "
                        f"strings, None, tensors and numpy arrays)")

    return enc(obj, "state"), tensors


def decode_tree(tree: Any, tensors: dict[str, torch.Tensor]) -> Any:
    """The inverse of :func:`encode_tree`.

    Raises:
        ValueError: a malformed tree or a missing tensor.

    Examples:
        >>> decode_tree({"@": "list", "v": [1, {"@": "float", "v": "inf"}]}, {})
        [1, inf]
    """
    used: set[str] = set()

    def dec(x: Any) -> Any:
        if x is None or isinstance(x, (bool, str, int, float)):
            return x
        if not isinstance(x, dict) or "@" not in x:
            raise ValueError(f"malformed state tree node {str(x)[:80]!r}")
        tag, v = x["@"], x.get("v")
        if tag == "dict":
            return {dec(k): dec(val) for k, val in v}
        if tag == "list":
            return [dec(e) for e in v]
        if tag == "tuple":
            return tuple(dec(e) for e in v)
        if tag == "float":
            if v not in _FLOAT_TAGS:
                raise ValueError(f"malformed float {v!r}")
            return _FLOAT_TAGS[v]
        if tag in ("tensor", "ndarray"):
            if v not in tensors:
                raise ValueError(f"the state names a tensor {v!r} its tensor file does not hold")
            used.add(v)
            if tag == "tensor":
                return tensors[v]
            return tensors[v].numpy().astype(np.dtype(x["dtype"]), copy=False)
        if tag == "npscalar":
            return np.dtype(x["dtype"]).type(dec(v))
        raise ValueError(f"unknown state tree tag {tag!r}")

    out = dec(tree)
    extra = set(tensors) - used
    if extra:
        raise ValueError(f"the tensor file holds tensors the state does not name: {sorted(extra)[:5]}")
    return out


def sha256_of(path: str | Path, chunk: int = 1 << 22) -> str:
    """The SHA-256 of a file, read in 4 MiB blocks.

    Examples:
        >>> import tempfile
        >>> p = Path(tempfile.mkdtemp()) / "x"
        >>> _ = p.write_bytes(b"abc")
        >>> sha256_of(p)[:16]
        'ba7816bf8f01cfea'
    """
    h = hashlib.sha256()
    with open(path, "rb") as f:
        while block := f.read(chunk):
            h.update(block)
    return h.hexdigest()


def write_bytes_synced(path: str | Path, data: bytes | memoryview) -> str:
    """Write ``data`` to a new file ``path`` with plain ``os.write`` calls, fsync it, and return its SHA-256.

    Raises:
        OSError: the file exists, or the write or the fsync failed (a full disk: ``ENOSPC``); a partial file
            may be left for the caller to remove with its temporary folder.

    Examples:
        >>> import tempfile
        >>> write_bytes_synced(Path(tempfile.mkdtemp()) / "x", b"abc")[:16]
        'ba7816bf8f01cfea'
    """
    view = memoryview(data).cast("B")
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o644)
    try:
        done = 0
        while done < len(view):
            done += os.write(fd, view[done:done + (1 << 26)])
        os.fsync(fd)
    finally:
        os.close(fd)
    return hashlib.sha256(view).hexdigest()


def fsync_dir(path: str | Path) -> None:
    """fsync a folder, so the names written in it survive a crash (skipped where the file system refuses)."""
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:  # pragma: no cover - a platform without directory handles
        return
    try:
        os.fsync(fd)
    except OSError as e:  # pragma: no cover - some file systems refuse directory fsync
        if e.errno not in (22, 95):          # EINVAL, EOPNOTSUPP: not supported there; anything else is real
            raise
    finally:
        os.close(fd)


def write_state(folder: str | Path, state: Any, name: str = "state") -> dict[str, str]:
    """Write ``state`` as ``<name>.json`` and ``<name>.safetensors`` in ``folder``, both fsynced.

    Returns:
        ``{file name: SHA-256}`` of the two files.

    Examples:
        >>> import tempfile
        >>> d = Path(tempfile.mkdtemp())
        >>> sorted(write_state(d, {"w": torch.zeros(2), "n": 1}))
        ['state.json', 'state.safetensors']
        >>> read_state(d)["n"]
        1
    """
    folder = Path(folder)
    tree, tensors = encode_tree(state)
    text = json.dumps({"format": "bbhgg-state-1", "tree": tree}, allow_nan=False).encode()
    return {f"{name}.safetensors": write_bytes_synced(folder / f"{name}.safetensors", _st_save(tensors)),
            f"{name}.json": write_bytes_synced(folder / f"{name}.json", text)}


def read_state(folder: str | Path, name: str = "state") -> Any:
    """Read what :func:`write_state` wrote (tensors on the CPU, whatever device they were saved from).

    Raises:
        ValueError: a file is unparsable or the two do not match (with the file's name).
        OSError: a file cannot be read.
    """
    folder = Path(folder)
    try:
        doc = json.loads((folder / f"{name}.json").read_bytes())
        if not isinstance(doc, dict) or doc.get("format") != "bbhgg-state-1":
            raise ValueError("not a bbhgg state file")
    except (ValueError, UnicodeDecodeError) as e:
        raise ValueError(f"{name}.json is unparsable: {e}") from None
    try:
        tensors = _st_load((folder / f"{name}.safetensors").read_bytes())
    except OSError:
        raise
    except Exception as e:  # noqa: BLE001 - safetensors raises its own error types on a bad header
        raise ValueError(f"{name}.safetensors is unparsable: {type(e).__name__}: {e}") from None
    try:
        return decode_tree(doc["tree"], tensors)
    except (ValueError, KeyError, TypeError) as e:
        raise ValueError(f"{name}.json does not match {name}.safetensors: {e}") from None
