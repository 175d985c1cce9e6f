"""Where a BboxEncoder's box-size bias comes from (issue 5): MONet's masks, the loss, or the encoder.

On one task's random-action frames (as ``perception_quality.py``: ``--episodes`` x ``--steps`` + 1 frames), per
object against the visible boxes (simulator ground truth, evaluation only), median signed errors in pixels of

* **MONet mask boxes**: the tight box of each slot's pixels with mask > 0.5 (pixel edges, the visible boxes'
  convention), i.e. what the masks the encoder learns from say;
* **the encoder's boxes** (``--bbox`` files, deterministic);

and the **loss landscape** of eq. 7 (fg + bg terms, :meth:`BboxEncoder.reconstruction_terms` as in
:meth:`BboxEncoder.loss`, without the KL and PC terms, the other slots at the encoder's boxes): each obstacle's matched slot is set to its visible box with the thin side
changed by ``d`` pixels, ``d`` in -1 .. 1.5; the ``d`` of the lowest loss is where eq. 7 wants that side (with the
soft masks and with their argmax); printed as nats per image above the lowest. Last line: one JSON object.

    MUJOCO_GL=egl LP_NUM_THREADS=0 python benchmarks/box_bias.py --task FetchMovingCom \\
        --bbox bbhgg/perception/assets/bbox_encoder.pt .cache/perception/bbox_edge/bbox_encoder.pt
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
import perception_quality as pq  # noqa: E402
from _common import emit  # noqa: E402

from bbhgg.perception import load_bbox_encoder, load_monet  # noqa: E402
from bbhgg.pipeline.index_inference import slot_rollouts  # noqa: E402
from bbhgg.perception.metrics import box_quality, match_slots  # noqa: E402
from bbhgg.perception.monet import images_to_float  # noqa: E402

SHIFTS = np.arange(-1.0, 1.51, 0.25)


def mask_boxes(masks: torch.Tensor, threshold: float = 0.5) -> tuple[np.ndarray, np.ndarray]:
    """Tight boxes (pixel edges -> normalised, align_corners) of ``masks > threshold`` ``[N, S, H, W]``; presence."""
    on = masks > threshold
    cols, rows = on.any(-2), on.any(-1)
    w, h = masks.shape[-1], masks.shape[-2]
    ar_w, ar_h = torch.arange(w), torch.arange(h)
    c0 = torch.where(cols, ar_w, w).amin(-1).float()
    c1 = torch.where(cols, ar_w, -1).amax(-1).float() + 1
    r0 = torch.where(rows, ar_h, h).amin(-1).float()
    r1 = torch.where(rows, ar_h, -1).amax(-1).float() + 1
    fx, fy = (lambda e: (e - 0.5) / (w - 1) * 2 - 1), (lambda e: (e - 0.5) / (h - 1) * 2 - 1)
    x0, x1, y0, y1 = fx(c0), fx(c1), fy(r0), fy(r1)
    boxes = torch.stack([(x0 + x1) / 2, (y0 + y1) / 2, (x1 - x0) / 2, (y1 - y0) / 2], -1)
    return boxes.numpy(), cols.any(-1).float().numpy()


def landscape(enc, x, masks, gt, every: int) -> dict:
    """Per obstacle row of ``gt``: the loss for each thin-side shift of its matched slot's box (visible box + d px)."""
    x, masks, gt = x[::every], masks[::every], gt[::every]
    px = (x.shape[-1] - 1) / 2
    with torch.no_grad():
        boxes, pres = enc.encode(x)
    out = {}
    for g in range(1, gt.shape[1]):
        match = [dict((c, s) for s, c in match_slots(boxes[i].numpy(), pres[i].numpy() > 0.8, gt[i])).get(g)
                 for i in range(len(x))]
        curve = []
        for d in SHIFTS:
            b = boxes.clone()
            for i, s in enumerate(match):
                if s is not None:
                    t = torch.as_tensor(gt[i, g], dtype=b.dtype)
                    thin = 2 + int(t[3] < t[2])
                    b[i, s] = t
                    b[i, s, thin] = t[thin] + d / px
            with torch.no_grad():
                fg, bg = enc.reconstruction_terms(x, masks, b, pres)
                curve.append(float((fg + bg).mean()))
        out[g] = curve
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--task", default="FetchMovingCom")
    ap.add_argument("--bbox", nargs="+", default=["bbhgg/perception/assets/bbox_encoder.pt"])
    ap.add_argument("--monet", default=".cache/perception/monet/monet.pt")
    ap.add_argument("--episodes", type=int, default=16)
    ap.add_argument("--steps", type=int, default=50)
    ap.add_argument("--every", type=int, default=8, help="landscape on every this many frames")
    args = ap.parse_args()
    torch.set_num_threads(1)
    seed = 2000 + pq.TASKS.index(args.task)
    encoders = [load_bbox_encoder(p) for p in args.bbox]
    roll = slot_rollouts(args.task, encoders[0], episodes=args.episodes, steps=args.steps, random_actions=True,
                         seed=seed, keys=pq.ROLL_KEYS + ("pixels",))
    truth = pq.task_ground_truth(args.task, roll)
    gt, present = truth["visible"], truth["present"]
    pixels = roll["pixels"].reshape(-1, *roll["pixels"].shape[-3:])
    x = images_to_float(pixels)
    monet = load_monet(args.monet)
    masks = torch.cat([monet.masks(x[i:i + 128]) for i in range(0, len(x), 128)])
    hard = torch.nn.functional.one_hot(masks.argmax(1), masks.shape[1]).permute(0, 3, 1, 2).float()
    size = x.shape[-1]
    rows = {}
    b, p = mask_boxes(masks[:, 1:])
    rows["monet mask > 0.5"] = box_quality(b, p, gt, present, image_size=size)
    for path, enc in zip(args.bbox, encoders):
        with torch.no_grad():
            eb, ep = enc.encode(x)
        rows[f"encoder {path}"] = box_quality(eb.numpy(), ep.numpy(), gt, present, image_size=size)
    print(f"# box bias on {args.task}: {len(x)} frames; per object median signed errors pred - true (px)")
    for name, q in rows.items():
        print(f"{name}: IoU {q['iou']:.3f}")
        for g, o in enumerate(q["objects"]):
            print(f"   object {g}: tp {o['tp']}/{o['n']} IoU {o['iou']:.3f} dx {o['dx_px']:+.2f} dy {o['dy_px']:+.2f} "
                  f"dhx {o['dhx_px']:+.2f} dhy {o['dhy_px']:+.2f}")
    best = {}
    for path, enc in zip(args.bbox, encoders):
        for kind, m in (("soft", masks), ("argmax", hard)):
            for g, curve in landscape(enc, x, m, gt, args.every).items():
                rel = [c - min(curve) for c in curve]          # nats per image above the lowest
                best[f"{path} {kind} object {g}"] = float(SHIFTS[int(np.argmin(curve))])
                print(f"loss vs thin-side shift, {kind} masks, other slots of {path}, object {g}: best "
                      f"{SHIFTS[int(np.argmin(curve))]:+.2f} px; " +
                      " ".join(f"{d:+.2f}:{r:.0f}" for d, r in zip(SHIFTS, rel)) + " (nats per image above the lowest)")
    emit({"task": args.task, "frames": len(x),
          "objects": {name: [{k: round(o[k], 3) for k in ("iou", "dx_px", "dy_px", "dhx_px", "dhy_px")}
                             for o in q["objects"]] for name, q in rows.items()},
          "best_thin_side_shift_px": best})


if __name__ == "__main__":
    main()
