"""Evaluation metrics of the perception (numpy only): adjusted Rand index, box IoU, slot-to-object matching.

Ground truth (the dataset's saved masks and boxes, the simulator's boxes) is used here, for evaluation only.
"""
from __future__ import annotations

import numpy as np
from scipy.optimize import linear_sum_assignment

__all__ = ["adjusted_rand_index", "foreground_ari", "box_iou", "match_slots", "visible_boxes"]


def adjusted_rand_index(true: np.ndarray, pred: np.ndarray) -> float:
    """Adjusted Rand index (Hubert & Arabie) of two labelings of the same points (sklearn's definition).

    Args:
        true: ``[N]`` integer labels.
        pred: ``[N]`` integer labels.

    Returns:
        ARI in [-1, 1]; 1.0 when both labelings agree up to a renaming (also when both have one cluster).

    Examples:
        >>> adjusted_rand_index(np.array([0, 0, 1, 1]), np.array([5, 5, 2, 2]))
        1.0
        >>> round(adjusted_rand_index(np.array([0, 0, 1, 1]), np.array([0, 1, 0, 1])), 3)
        -0.5
    """
    true, pred = np.asarray(true).ravel(), np.asarray(pred).ravel()
    if true.shape != pred.shape:
        raise ValueError(f"labelings differ in size: {true.shape} and {pred.shape}")
    n = true.size
    if n < 2:
        return 1.0
    _, t = np.unique(true, return_inverse=True)
    _, p = np.unique(pred, return_inverse=True)
    table = np.zeros((t.max() + 1, p.max() + 1), dtype=np.int64)
    np.add.at(table, (t, p), 1)

    def comb2(x):
        x = np.asarray(x, dtype=np.float64)
        return (x * (x - 1) / 2).sum()

    index = comb2(table)
    a, b = comb2(table.sum(1)), comb2(table.sum(0))
    expected = a * b / comb2(n)
    maximum = (a + b) / 2
    if maximum == expected:  # one cluster in both, or all singletons in both
        return 1.0
    return float((index - expected) / (maximum - expected))


def foreground_ari(gt_mask: np.ndarray, slot_masks: np.ndarray) -> float:
    """ARI over the ground-truth foreground pixels of one image (the MONet paper's "FG-ARI").

    Args:
        gt_mask: ``[H, W]`` integer segmentation, 0 = background.
        slot_masks: ``[S, H, W]`` predicted soft masks; each pixel goes to its arg-max slot.

    Returns:
        The ARI, or NaN when the image has fewer than 2 foreground pixels.
    """
    fg = gt_mask > 0
    if fg.sum() < 2:
        return float("nan")
    return adjusted_rand_index(gt_mask[fg], np.argmax(slot_masks, axis=0)[fg])


def box_iou(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """IoU of axis-aligned boxes ``(cx, cy, hx, hy)`` (any units, broadcast over leading dims).

    Examples:
        >>> float(box_iou(np.array([0.0, 0.0, 1.0, 1.0]), np.array([1.0, 0.0, 1.0, 1.0])))
        0.3333333333333333
    """
    a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    lo = np.maximum(a[..., :2] - a[..., 2:], b[..., :2] - b[..., 2:])
    hi = np.minimum(a[..., :2] + a[..., 2:], b[..., :2] + b[..., 2:])
    inter = np.prod(np.clip(hi - lo, 0.0, None), axis=-1)
    union = np.prod(2 * a[..., 2:], axis=-1) + np.prod(2 * b[..., 2:], axis=-1) - inter
    return np.where(union > 0, inter / np.where(union > 0, union, 1.0), 0.0)


def match_slots(pred_boxes: np.ndarray, present: np.ndarray, gt_boxes: np.ndarray) -> list[tuple[int, int]]:
    """Match the present predicted slots to ground-truth objects (``linear_sum_assignment`` on centre distance).

    Args:
        pred_boxes: ``[S, 4]`` predicted ``(cx, cy, hx, hy)``.
        present: ``[S]`` bool, the slots predicted present.
        gt_boxes: ``[G, 4]`` ground-truth boxes of the objects in the image.

    Returns:
        ``(slot, object)`` pairs, at most ``min(#present, G)``.

    Examples:
        >>> p = np.array([[0.5, 0.5, 0.1, 0.1], [-0.5, 0.0, 0.1, 0.1], [0.0, 0.0, 0.1, 0.1]])
        >>> g = np.array([[-0.45, 0.0, 0.1, 0.1], [0.5, 0.52, 0.1, 0.1]])
        >>> match_slots(p, np.array([True, True, False]), g)
        [(0, 1), (1, 0)]
    """
    slots = np.flatnonzero(present)
    if len(slots) == 0 or len(gt_boxes) == 0:
        return []
    cost = np.linalg.norm(pred_boxes[slots, None, :2] - gt_boxes[None, :, :2], axis=-1)
    rows, cols = linear_sum_assignment(cost)
    return sorted((int(slots[r]), int(c)) for r, c in zip(rows, cols))


def box_quality(pred_boxes: np.ndarray, pred_presence: np.ndarray, gt_boxes: np.ndarray, gt_present: np.ndarray, *,
                image_size: int, threshold: float = 0.8, gate_px: float = 2.0,
                metres_per_unit: float | None = None) -> dict:
    """Box and presence quality of per-slot predictions against ground-truth boxes, image by image.

    Per image the slots with presence > ``threshold`` are matched to the ground-truth objects by
    :func:`match_slots`; a match is a true positive when the predicted centre lies inside the ground-truth box
    dilated by ``gate_px`` pixels, otherwise it counts as a false positive and a false negative. Unmatched present
    slots are false positives, unmatched objects false negatives.

    Args:
        pred_boxes: ``[N, S, 4]`` predicted ``(cx, cy, hx, hy)``, normalised image units.
        pred_presence: ``[N, S]`` presence in [0, 1].
        gt_boxes: ``[N, G, 4]`` ground-truth boxes, normalised image units.
        gt_present: ``[N, G]`` bool, which ground-truth rows are objects in the image.

    Keyword Args:
        image_size (int): pixels per side (normalised unit -> pixel: ``(image_size - 1) / 2``).
        threshold (float): presence threshold. Defaults to 0.8.
        gate_px (float): dilation of the true-positive gate, pixels. Defaults to 2.
        metres_per_unit (float, optional): also report errors in metres with this scale.

    Returns:
        dict with ``center_error_px`` and ``half_size_error_px`` (medians over true positives; the centre error
        is the Euclidean distance, the half-size error the mean absolute error of the two half extents),
        ``iou`` (median), ``precision``, ``recall``, ``presence_f1``, ``tp``, ``fp``, ``fn``, with
        ``metres_per_unit`` ``center_error_m`` and ``half_size_error_m``, and ``objects``: per ground-truth row
        ``g`` a dict of its ``tp`` and ``n`` (frames where it is present), median ``center_error_px`` and
        ``iou``, and the median *signed* errors ``dx_px``, ``dy_px`` (predicted minus true centre) and
        ``dhx_px``, ``dhy_px`` (predicted minus true half size), which tell a bias from noise.
    """
    px = (image_size - 1) / 2.0
    centre, half, ious = [], [], []
    n_obj = np.asarray(gt_present).shape[1]
    per = [{"c": [], "d": [], "iou": [], "tp": 0, "n": 0} for _ in range(n_obj)]
    tp = fp = fn = 0
    for i in range(len(pred_boxes)):
        rows = np.flatnonzero(np.asarray(gt_present[i], dtype=bool))
        gt = np.asarray(gt_boxes[i])[rows]
        present = np.asarray(pred_presence[i]) > threshold
        pairs = match_slots(np.asarray(pred_boxes[i]), present, gt)
        good = 0
        for r in rows:
            per[r]["n"] += 1
        for s, g in pairs:
            p, t = np.asarray(pred_boxes[i][s], dtype=np.float64), gt[g].astype(np.float64)
            if np.all(np.abs(p[:2] - t[:2]) <= t[2:] + gate_px / px):
                good += 1
                centre.append(np.linalg.norm(p[:2] - t[:2]) * px)
                half.append(np.abs(p[2:] - t[2:]).mean() * px)
                ious.append(float(box_iou(p, t)))
                o = per[rows[g]]
                o["tp"] += 1
                o["c"].append(centre[-1])
                o["iou"].append(ious[-1])
                o["d"].append((p - t) * px)
        tp += good
        fp += int(present.sum()) - good
        fn += len(gt) - good
    precision = tp / (tp + fp) if tp + fp else float("nan")
    recall = tp / (tp + fn) if tp + fn else float("nan")
    f1 = 2 * precision * recall / (precision + recall) if tp else 0.0
    out = {"center_error_px": float(np.median(centre)) if centre else float("nan"),
           "half_size_error_px": float(np.median(half)) if half else float("nan"),
           "iou": float(np.median(ious)) if ious else float("nan"),
           "precision": precision, "recall": recall, "presence_f1": f1, "tp": tp, "fp": fp, "fn": fn}
    if metres_per_unit is not None:
        out["center_error_m"] = out["center_error_px"] / px * metres_per_unit
        out["half_size_error_m"] = out["half_size_error_px"] / px * metres_per_unit
    out["objects"] = []
    for o in per:
        d = np.median(o["d"], axis=0) if o["d"] else np.full(4, np.nan)
        out["objects"].append({"tp": o["tp"], "n": o["n"],
                               "center_error_px": float(np.median(o["c"])) if o["c"] else float("nan"),
                               "iou": float(np.median(o["iou"])) if o["iou"] else float("nan"),
                               **{k: float(v) for k, v in zip(("dx_px", "dy_px", "dhx_px", "dhy_px"), d)}})
    return out


__all__.append("box_quality")


def visible_boxes(camera, centre: np.ndarray, size: np.ndarray, rotation: np.ndarray | None = None, *,
                  shape: str = "box", clip: bool = True, rim_points: int = 96) -> np.ndarray:
    """The box of what a straight-down pinhole camera sees of 3-D boxes or cylinders (normalised image units).

    The silhouette of a convex solid is the hull of its projected corners (a box) or of its two projected rims
    (a cylinder, rims sampled at ``rim_points``); its bounding box is returned. Through a perspective camera an
    object's top face is nearer and so drawn larger and further from the image centre than its footprint on the
    table: the seen box is the union of both (and of every face in between), not the footprint. With ``clip``
    the box is cut to the picture (pixel edges ``0 .. W``, ``0 .. H``); an object wholly outside has half size 0.

    Args:
        camera: a :class:`bbhgg.envs.TopDownCamera` (only its ``world_to_pixel`` with a per-point height,
            ``pixel_to_normalized``, ``width`` and ``height`` are used).
        centre: ``[..., 3]`` world centres, metres.
        size: ``[..., 3]`` half extents ``(hx, hy, hz)`` of a box, or ``[..., 2]`` ``(radius, half height)`` of a
            cylinder (MuJoCo's geom sizes), metres.
        rotation: ``[..., 3, 3]`` body-to-world rotation matrices; None for axis-aligned, upright objects.

    Keyword Args:
        shape (str): ``"box"`` or ``"cylinder"`` (axis along the body's z). Defaults to ``"box"``.
        clip (bool): cut the box to the picture. Defaults to True.
        rim_points (int): points per cylinder rim. Defaults to 96 (bounding box within 0.06 % of the radius).

    Returns:
        ``[..., 4]`` ``(cx, cy, sx, sy)`` in normalised image units (align_corners, as the BboxEncoder).

    Examples:
        >>> from bbhgg.envs import TopDownCamera
        >>> cam = TopDownCamera(pos=(0.0, 0.0, 2.0), fovy=30.0, width=64, height=64, plane_z=0.0)
        >>> foot = cam.world_box_to_normalized(np.array([0.0, 0.0, 0.1, 0.1]))
        >>> seen = visible_boxes(cam, np.array([0.0, 0.0, 0.1]), np.array([0.1, 0.1, 0.1]))
        >>> np.round(seen[2:] / foot[2:], 4)            # the top face, 1.8 m from the camera instead of 2 m
        array([1.1111, 1.1111])
    """
    centre, size = np.asarray(centre, dtype=np.float64), np.asarray(size, dtype=np.float64)
    if shape == "box":
        corners = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], dtype=np.float64)
        local = corners * size[..., None, :3]                                           # [..., 8, 3]
    elif shape == "cylinder":
        a = np.linspace(0.0, 2 * np.pi, rim_points, endpoint=False)
        rim = np.stack([np.cos(a), np.sin(a)], -1)                                      # [P, 2]
        r, h = size[..., 0, None, None], size[..., -1, None, None]
        flat = np.concatenate([np.broadcast_to(rim, (*size.shape[:-1], rim_points, 2)) * r] * 2, axis=-2)
        z = np.concatenate([np.broadcast_to(-h, (*size.shape[:-1], rim_points, 1)),
                            np.broadcast_to(h, (*size.shape[:-1], rim_points, 1))], axis=-2)
        local = np.concatenate([flat, z], -1)                                           # [..., 2P, 3]
    else:
        raise ValueError(f"shape must be 'box' or 'cylinder', got {shape!r}")
    if rotation is not None:
        local = np.einsum("...ij,...pj->...pi", np.asarray(rotation, dtype=np.float64), local)
    world = centre[..., None, :] + local
    uv = camera.world_to_pixel(world[..., :2], z=world[..., 2])                         # [..., P, 2]
    lo, hi = uv.min(-2), uv.max(-2)
    if clip:
        limit = np.array([camera.width, camera.height], dtype=np.float64)
        lo, hi = np.clip(lo, 0.0, limit), np.clip(hi, 0.0, limit)
    lo, hi = camera.pixel_to_normalized(lo), camera.pixel_to_normalized(hi)
    return np.concatenate([(lo + hi) / 2, (hi - lo) / 2], -1)
