"""Private numpy/torch plumbing shared by the graph modules: compute in numpy, hand back what came in."""
from __future__ import annotations

import numpy as np
import torch

__all__ = ["as_numpy", "float_dtype", "like"]


def as_numpy(x) -> np.ndarray:
    """Any array-like (torch tensor on any device, numpy array, list) as a numpy array, without copying if possible."""
    if isinstance(x, torch.Tensor):
        return x.detach().cpu().numpy()
    return np.asarray(x)


def like(result: np.ndarray, *inputs):
    """``result`` as a torch tensor on the first torch input's device if any input is torch, else as is."""
    for x in inputs:
        if isinstance(x, torch.Tensor):
            return torch.from_numpy(np.ascontiguousarray(result)).to(x.device)
    return result


def float_dtype(*inputs) -> np.dtype:
    """float64 if any input is float64, else float32 (integer and bool inputs count as float32)."""
    for x in inputs:
        if isinstance(x, torch.Tensor):
            if x.dtype == torch.float64:
                return np.dtype(np.float64)
        elif np.asarray(x).dtype == np.float64:
            return np.dtype(np.float64)
    return np.dtype(np.float32)
