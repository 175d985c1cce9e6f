"""Atomic weight files and safe loading (``torch.load(..., weights_only=True)``) for the perception models.

Every weight file :func:`save_atomic` writes gets a ``<file>.sha256`` sidecar (``sha256sum`` format, so
``sha256sum -c bbox_encoder.pt.sha256`` checks it too); :func:`load_weights` checks the file against it, and the
shipped encoder against :data:`bbhgg.perception.shipped.SHIPPED_ENCODER_SHA256`, so flipped or truncated bytes are
one clear error instead of silently different weights.
"""
from __future__ import annotations

import hashlib
import io
import json
import os
import warnings
from pathlib import Path
from typing import Any

import torch

__all__ = ["save_atomic", "load_weights", "write_json_atomic", "digest_path", "DEFAULT_CACHE"]

#: Default cache folder of perception outputs, relative to the working directory (the repo root); git-ignored.
DEFAULT_CACHE = Path(".cache") / "perception"


def digest_path(path: str | Path) -> Path:
    """The SHA-256 sidecar of a weight file: ``<file>.sha256``.

    Examples:
        >>> digest_path("out/bbox_encoder.pt").name
        'bbox_encoder.pt.sha256'
    """
    path = Path(path)
    return path.with_name(path.name + ".sha256")


def save_atomic(obj: Any, path: str | Path) -> Path:
    """``torch.save`` to ``path`` through a temporary file, fsync and ``os.replace`` (a kill never leaves half a file),
    and its SHA-256 to the sidecar :func:`digest_path` (written first: a kill in between gives a clear mismatch at
    load, never unchecked weights).

    Examples:
        >>> import tempfile
        >>> p = save_atomic({"model": {"w": torch.ones(2)}}, Path(tempfile.mkdtemp()) / "m.pt")
        >>> load_weights(p, "test")["model"]["w"]
        tensor([1., 1.])
        >>> _ = p.write_bytes(p.read_bytes()[:-16] + bytes(16))             # 16 bytes changed
        >>> load_weights(p, "test")
        Traceback (most recent call last):
        ...
        ValueError: ... does not match its SHA-256 ...
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    buf = io.BytesIO()
    torch.save(obj, buf)
    data = buf.getvalue()
    sidecar, tmp_sidecar = digest_path(path), path.with_name(f".{path.name}.sha256.tmp")
    for target, tmp, payload in ((sidecar, tmp_sidecar, f"{hashlib.sha256(data).hexdigest()}  {path.name}\n".encode()),
                                 (path, path.with_name(f".{path.name}.tmp"), data)):
        with open(tmp, "wb") as f:
            f.write(payload)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, target)
    return path


def write_json_atomic(obj: Any, path: str | Path) -> Path:
    """Write ``obj`` as JSON to ``path`` atomically."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(json.dumps(obj, indent=2))
    os.replace(tmp, path)
    return path


def load_weights(path: str | Path, what: str, map_location: str | torch.device = "cpu") -> dict:
    """``torch.load(path, weights_only=True)`` with clear errors for a missing or unreadable file.

    Raises:
        FileNotFoundError: no such file (the message says which recipe writes it).
        ValueError: the file cannot be read as a weights-only checkpoint dict.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"no {what} checkpoint at {path}; train one with "
                                f"recipes/train_{'monet' if what == 'MONet' else 'bbox_encoder'}.py")
    data = path.read_bytes()
    _check_digest(path, data)
    try:
        state = torch.load(io.BytesIO(data), map_location=map_location, weights_only=True)
    except Exception as e:  # noqa: BLE001 - truncated, corrupt or not a torch file: all are a bad checkpoint
        raise ValueError(f"{path} is not a readable {what} checkpoint ({type(e).__name__}: {e})") from None
    if not isinstance(state, dict):
        raise ValueError(f"{path} is not a {what} checkpoint (got a {type(state).__name__}, expected a dict)")
    return state


def _check_digest(path: Path, data: bytes) -> None:
    """Raise ValueError if ``data`` (the bytes of ``path``) is not what its digest says."""
    from bbhgg.perception.shipped import SHIPPED_ENCODER, SHIPPED_ENCODER_SHA256

    sha = hashlib.sha256(data).hexdigest()
    sidecar = digest_path(path)
    if path.resolve() == SHIPPED_ENCODER.resolve():
        expected, source = SHIPPED_ENCODER_SHA256, "the package's record (bbhgg.perception.shipped)"
    elif sidecar.is_file():
        text = sidecar.read_text(errors="replace").split()
        expected, source = (text[0] if text else ""), str(sidecar)
    else:
        warnings.warn(f"{path} has no SHA-256 sidecar {sidecar.name} (written before bbhgg kept one): its integrity "
                      f"cannot be checked; `sha256sum {path.name} > {sidecar.name}` records the file as it is",
                      stacklevel=3)
        return
    if sha != expected:
        raise ValueError(f"{path} does not match its SHA-256 in {source} ({sha[:12]}..., expected {expected[:12]}...): "
                         f"the file is corrupt or was changed; restore it or train it again")


def load_model(path: str | Path, what: str, model_cls, config_cls, map_location: str | torch.device = "cpu"):
    """Rebuild a ``model_cls(config_cls.from_dict(state["config"]))`` saved as ``{"config", "model"}`` by a
    perception recipe and load its weights, in eval mode.

    Raises:
        FileNotFoundError: no such file.
        ValueError: the file is unreadable or not a checkpoint of that model's layout.
    """
    state = load_weights(path, what, map_location)
    model_state = state.get("model") if isinstance(state.get("model"), dict) else {}
    bad = [k for k, v in model_state.items()
           if isinstance(v, torch.Tensor) and v.is_floating_point() and not bool(torch.isfinite(v).all())]
    if bad:
        raise ValueError(f"{path}: the {what} weights {bad[:3]} hold NaN or inf values")
    try:
        model = model_cls(config_cls.from_dict(state["config"]))
        model.load_state_dict(state["model"])
    except (KeyError, TypeError, RuntimeError) as e:
        raise ValueError(f"{path} is not a {what} checkpoint of a known layout: {type(e).__name__}: {e}") from None
    return model.eval()
