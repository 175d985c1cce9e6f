"""Duplicate-slot suppression: one present slot per object (non-maximum suppression over the K slots).

MONet may split one object's colour over two slots (a "spill-over" slot), and the BboxEncoder then gives that
object two present slots with nearly the same box. :func:`suppress_duplicates` keeps, of every group of present
slots whose boxes overlap by more than an IoU threshold, the one with the highest presence, and sets the others'
presence to 0: greedy non-maximum suppression as in object detectors, vectorised over the batch (the loop runs
over the K slots only). Two different objects of the paper's tasks never overlap that much (the puck's box inside
a bar's box has IoU < 0.3).
"""
from __future__ import annotations

import torch

__all__ = ["box_iou_torch", "suppress_duplicates"]


def box_iou_torch(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """IoU of axis-aligned boxes ``(cx, cy, hx, hy)``, broadcast over leading dims.

    Examples:
        >>> float(box_iou_torch(torch.tensor([0.0, 0.0, 1.0, 1.0]), torch.tensor([1.0, 0.0, 1.0, 1.0])))
        0.3333333432674408
    """
    lo = torch.maximum(a[..., :2] - a[..., 2:], b[..., :2] - b[..., 2:])
    hi = torch.minimum(a[..., :2] + a[..., 2:], b[..., :2] + b[..., 2:])
    inter = (hi - lo).clamp_min(0).prod(-1)
    union = (2 * a[..., 2:]).prod(-1) + (2 * b[..., 2:]).prod(-1) - inter
    return torch.where(union > 0, inter / union.clamp_min(torch.finfo(union.dtype).tiny), torch.zeros_like(inter))


def suppress_duplicates(boxes: torch.Tensor, presence: torch.Tensor, *, iou_threshold: float = 0.5,
                        presence_threshold: float = 0.8) -> torch.Tensor:
    """Presence with duplicate slots switched off.

    Args:
        boxes: ``[..., K, 4]`` slot boxes ``(cx, cy, hx, hy)``.
        presence: ``[..., K]`` slot presence in [0, 1].

    Keyword Args:
        iou_threshold (float): two present slots whose boxes overlap by more than this are one object.
        presence_threshold (float): slots with presence above this count as present (index inference's 0.8).

    Returns:
        ``[..., K]``: ``presence`` with every suppressed slot set to 0 (the others unchanged).

    Examples:
        >>> b = torch.tensor([[0.0, 0.0, 0.1, 0.1], [0.01, 0.0, 0.1, 0.1], [0.5, 0.5, 0.1, 0.1]])
        >>> suppress_duplicates(b, torch.tensor([0.95, 0.99, 0.9]))
        tensor([0.0000, 0.9900, 0.9000])
    """
    if boxes.shape[:-1] != presence.shape or boxes.shape[-1] != 4:
        raise ValueError(f"boxes [..., K, 4] and presence [..., K] expected, got {tuple(boxes.shape)}, "
                         f"{tuple(presence.shape)}")
    k = presence.shape[-1]
    iou = box_iou_torch(boxes.unsqueeze(-2), boxes.unsqueeze(-3))                      # [..., K, K]
    order = presence.argsort(dim=-1, descending=True, stable=True)                       # [..., K]
    keep = presence > presence_threshold
    for r in range(k):                                          # greedy, strongest first: K steps over the batch
        i = order[..., r : r + 1]                                                        # [..., 1]
        kept_i = keep.gather(-1, i)                                                      # [..., 1]
        overlap = iou.gather(-2, i.unsqueeze(-1).expand(*i.shape, k)).squeeze(-2) > iou_threshold   # [..., K]
        weaker = torch.zeros_like(keep).scatter(-1, order[..., r + 1:], True) if r + 1 < k else torch.zeros_like(keep)
        keep = keep & ~(kept_i & overlap & weaker)
    return torch.where(keep | (presence <= presence_threshold), presence, torch.zeros_like(presence))
