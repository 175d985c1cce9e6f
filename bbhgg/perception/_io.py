"""Atomic weight files and safe loading (``torch.load(..., weights_only=True)``) for the perception models."""
from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

import torch

__all__ = ["save_atomic", "load_weights", "write_json_atomic", "DEFAULT_CACHE"]

#: Default cache folder of perception outputs, relative to the working directory (the repo root); git-ignored.
DEFAULT_CACHE = Path(".cache") / "perception"


def save_atomic(obj: Any, path: str | Path) -> Path:
    """``torch.save`` to ``path`` through a temporary file, fsync and ``os.replace`` (a kill never leaves half a file)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp")
    with open(tmp, "wb") as f:
        torch.save(obj, f)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)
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
    try:
        state = torch.load(path, map_location=map_location, weights_only=True)
    except Exception as e:  # noqa: BLE001 - truncated, corrupt or not a torch file: all are a bad checkpoint
        raise ValueError(f"{path} is not a readable {what} checkpoint ({type(e).__name__}: {e})") from None
    if not isinstance(state, dict):
        raise ValueError(f"{path} is not a {what} checkpoint (got a {type(state).__name__}, expected a dict)")
    return state


def load_model(path: str | Path, what: str, model_cls, config_cls, map_location: str | torch.device = "cpu"):
    """Rebuild a ``model_cls(config_cls.from_dict(state["config"]))`` saved as ``{"config", "model"}`` by a
    perception recipe and load its weights, in eval mode.

    Raises:
        FileNotFoundError: no such file.
        ValueError: the file is unreadable or not a checkpoint of that model's layout.
    """
    state = load_weights(path, what, map_location)
    try:
        model = model_cls(config_cls.from_dict(state["config"]))
        model.load_state_dict(state["model"])
    except (KeyError, TypeError, RuntimeError) as e:
        raise ValueError(f"{path} is not a {what} checkpoint of a known layout: {type(e).__name__}: {e}") from None
    return model.eval()
