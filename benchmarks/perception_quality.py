"""How good the perception is, against the simulator's and the dataset's ground truth (issue 5).

Ground truth is used here only, never in training:

* **dataset** (its held-out tail, never trained on by MONet or the BboxEncoder): MONet's foreground ARI against the
  saved segmentation; the BboxEncoder's boxes against the saved boxes (the box of each object's visible pixel
  centres, normalised image units);
* **tasks** (the four paper tasks, ``make_env(task, n_envs, from_pixels=True)`` with uniform random actions,
  every frame of ``--episodes`` episodes of ``--steps`` steps): the encoder's boxes against the simulator's
  objects, two ways: **visible** (the headline figures): the box of what the task camera shows of each object,
  :func:`bbhgg.perception.metrics.visible_boxes` of the simulator's puck (pose and orientation) and obstacles
  (centre, geom half extents) through the task's pinhole camera, cut to the picture; the objects' tops stand
  4-20 cm above the table and are drawn larger and further out than their footprint, and FetchMovingCom's
  0.6 m wall is wider than the 0.55 m picture (this box agrees with a 1024-pixel segmentation render to
  0.03 px). **footprint** (the earlier definition, kept for comparison): the simulator's ``object_box``/
  ``obstacle_boxes`` (footprint half extents) mapped through the camera on the table plane, not cut. Frames
  where random actions pushed the puck off the table or its centre out of the picture count it as absent;
* slots are matched to objects per image by ``linear_sum_assignment`` on centre distance
  (:func:`bbhgg.perception.metrics.box_quality`; a match counts if the predicted centre lies within the true
  box dilated by 2 px); centre error = Euclidean distance of the centres, half-size error = mean absolute
  error of the two half extents, in pixels and (tasks) metres; median IoU; presence precision, recall, F1 at
  presence > 0.8;
* **index inference** (Algorithm 1 with slot grouping, 10 + 10 episodes, 50 steps) on each task for ``--seeds``
  seeds, checked against the simulator: the puck's group must hold the slot nearest the simulator's puck, and
  each obstacle group exactly one of the slots nearest the simulator's obstacles (one group per obstacle);
* **merged** rows: what :class:`~bbhgg.transforms.SlotsToBoxes` gives the agent (one union box per group of the
  first seed's index inference, presence the group's largest), scored as above;
* **wall-clock**: dataset generation (re-measured on ``--gen-images`` images into a temporary folder and scaled
  to 38 400), MONet and BboxEncoder training (their ``summary.json``: training loop plus, for the BboxEncoder,
  the MONet mask pass, re-measured on ``--gen-images`` images and scaled to 19 200);
* **encoder cost**: :class:`~bbhgg.transforms.BboxEncoderTransform` on a batch of 32 frames, one thread, ms per
  frame (median of rounds).

A table (and per task and object the median signed centre and half-size errors, to tell a bias from noise),
then, last, one JSON line; its ``center_error_px``, ``half_size_error_px``, ``iou`` and ``presence_f1`` are the
worst of the four tasks against the visible boxes, ``footprint_*`` the same against the footprints,
``dataset_*`` the dataset's, ``ari`` MONet's on the dataset. ``presence_f1`` (since 2026-12-15) is that of the
slots :class:`~bbhgg.transforms.BboxEncoderTransform` gives with ``suppress_iou=0.5`` (the "dup. suppressed" rows:
a second slot on the same object switched off), ``raw_presence_f1`` that of the raw slots, which hold a
duplicate puck slot in most frames (earlier records' ``presence_f1``), ``merged_presence_f1`` that of the slot
groups the agent sees.

    MUJOCO_GL=egl LP_NUM_THREADS=0 python benchmarks/perception_quality.py [--quick]
    ... perception_quality.py --bbox .cache/perception/bbox_edge [--dataset .cache/datasets/objects64_edge]

``--bbox`` (default ``<cache>/bbox``, else the shipped encoder ``bbhgg/perception/assets/bbox_encoder.pt``) and
``--monet`` (default ``<cache>/monet``) are the training folders whose ``bbox_encoder.pt`` / ``monet.pt`` are scored
and whose ``summary.json`` gives the training wall-clock. On a fresh clone (no MONet checkpoint, no dataset: both
come from the perception recipes, docs/perception.md) it scores the shipped encoder on the task images, index
inference and the encoder's cost, and leaves the dataset and MONet figures out (null in the JSON).
"""
from __future__ import annotations

import argparse
import json
import math
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("LP_NUM_THREADS", "0")

import numpy as np  # noqa: E402
import torch  # noqa: E402
from tensordict import TensorDict  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import emit, machine  # noqa: E402

from bbhgg.envs import make_env  # noqa: E402
from bbhgg.envs.tasks import get_task  # noqa: E402
from bbhgg.perception import ObjectDataset, generate_dataset, load_bbox_encoder, load_monet  # noqa: E402
from bbhgg.pipeline.index_inference import infer_indices, slot_rollouts  # noqa: E402
from bbhgg.perception.metrics import box_quality, foreground_ari, visible_boxes  # noqa: E402
from bbhgg.perception.duplicates import suppress_duplicates  # noqa: E402
from bbhgg.perception.monet import images_to_float  # noqa: E402
from bbhgg.transforms import BboxEncoderTransform  # noqa: E402

TASKS = ["FetchMovingObstacle", "FetchMovingCom", "FetchDoubleObstacle", "FetchSlideObstacle"]


def dataset_quality(monet, encoder, ds: ObjectDataset, holdout: int, n: int) -> dict:
    lo = len(ds) - holdout
    images = torch.from_numpy(np.array(ds.images[lo:lo + n]))
    gt_masks, gt_boxes, gt_present = np.asarray(ds.masks[lo:lo + n]), np.asarray(ds.boxes[lo:lo + n]), \
        np.asarray(ds.present[lo:lo + n])
    aris, boxes, pres = [], [], []
    with torch.no_grad():
        for i in range(0, n, 64):
            x = images_to_float(images[i:i + 64])
            if monet is not None:
                m = monet.masks(x).numpy()
                aris += [foreground_ari(gt_masks[i + j], m[j]) for j in range(len(m))]
            b, p = encoder.encode(x)
            boxes.append(b.numpy())
            pres.append(p.numpy())
    boxes, pres = np.concatenate(boxes), np.concatenate(pres)
    q = box_quality(boxes, pres, gt_boxes, gt_present, image_size=ds.images.shape[1])
    q["suppressed"] = box_quality(boxes, suppress_duplicates(torch.from_numpy(boxes), torch.from_numpy(pres),
                                                             iou_threshold=SUPPRESS_IOU).numpy(),
                                  gt_boxes, gt_present, image_size=ds.images.shape[1])
    q["ari"] = float(np.nanmean(aris)) if aris else float("nan")
    q["images"] = n
    return q


#: the duplicate-suppression IoU of the "suppressed" rows (BboxEncoderTransform's ``suppress_iou``)
SUPPRESS_IOU = 0.5
ROLL_KEYS = ("object_box", "obstacle_boxes", "achieved_goal", "observation")
_ROLLS: dict = {}


def task_rollout(task: str, encoder, episodes: int, steps: int, seed: int) -> dict:
    """Random-action rollout through the encoder with the simulator's state (cached: the task and merged rows
    score the same frames)."""
    key = (task, episodes, steps, seed)
    if key not in _ROLLS:
        _ROLLS[key] = slot_rollouts(task, encoder, episodes=episodes, steps=steps, random_actions=True, seed=seed,
                                    keys=ROLL_KEYS)
    return _ROLLS[key]


def task_ground_truth(task: str, roll: dict) -> dict:
    """``footprint`` and ``visible`` boxes ``[N, 1 + k, 4]`` (normalised image units) and ``present`` ``[N, 1 + k]``.

    ``visible``: what the camera shows (perspective, puck orientation, cut to the picture), see the module
    docstring; ``footprint``: the simulator's table-plane boxes through the camera on the table plane.
    """
    from scipy.spatial.transform import Rotation

    env = make_env(task, 1)
    cam, spec = env.camera, env.task
    half_z = np.array([env.model.geom_size[g][2] for g in env.ids.obstacle_geoms])
    env.close()
    gt = torch.cat([roll["object_box"].unsqueeze(-2), roll["obstacle_boxes"]], dim=-2)     # [E, T+1, 1+k, 4]
    k = gt.shape[-2] - 1
    footprint = cam.world_box_to_normalized(gt.double()).reshape(-1, 1 + k, 4).numpy()
    puck = roll["achieved_goal"].reshape(-1, 3).double().numpy()
    # the observation's puck angles (bbhgg.envs._kinematics.mat2euler, as gymnasium-robotics) are scipy's "XYZ"
    rot = Rotation.from_euler("XYZ", roll["observation"].reshape(-1, roll["observation"].shape[-1])[:, 11:14]
                              .double().numpy()).as_matrix()
    size = np.broadcast_to(np.asarray(spec.puck.size, dtype=np.float64), (len(puck), len(spec.puck.size)))
    boxes = [visible_boxes(cam, puck, size, rot, shape=spec.puck.shape)]
    if k:
        ob = roll["obstacle_boxes"].reshape(-1, k, 4).double().numpy()
        centre = np.concatenate([ob[..., :2], np.broadcast_to(spec.table_top + half_z, ob.shape[:2])[..., None]], -1)
        size = np.concatenate([ob[..., 2:], np.broadcast_to(half_z, ob.shape[:2])[..., None]], -1)
        boxes.append(visible_boxes(cam, centre, size))
    visible = np.concatenate([boxes[0][:, None], *boxes[1:]], axis=1)
    present = np.ones(footprint.shape[:2], bool)
    # a puck pushed off the table or out of the picture is not in the image
    on_table = puck[:, 2] > cam.plane_z
    present[:, 0] = on_table & np.all(np.abs(footprint[:, 0, :2]) <= 1.0, axis=-1)
    return {"footprint": footprint, "visible": visible, "present": present}


def _metres_per_unit(task: str) -> tuple[object, float]:
    cam = make_env(task, 1).camera
    return cam, 2 * cam.half_extent_x() / cam.width * (cam.width - 1) / 2


def task_quality(task: str, encoder, episodes: int, steps: int, seed: int) -> dict:
    """Per-slot box quality against both ground truths: ``{"visible": {...}, "footprint": {...}}``."""
    roll = task_rollout(task, encoder, episodes, steps, seed)
    gt = task_ground_truth(task, roll)
    cam, mx = _metres_per_unit(task)
    pred = roll["slot_boxes"].reshape(-1, roll["slot_boxes"].shape[-2], 4)
    pres = roll["slot_presence"].reshape(-1, roll["slot_presence"].shape[-1])
    out = {}
    for which in ("visible", "footprint"):
        q = box_quality(pred.numpy(), pres.numpy(), gt[which], gt["present"], image_size=cam.width,
                        metres_per_unit=mx)
        q["frames"] = len(pred)
        q["puck_not_in_view"] = int((~gt["present"][:, 0]).sum())
        out[which] = q
    # what BboxEncoderTransform(suppress_iou=SUPPRESS_IOU) gives: duplicate slots switched off
    out["suppressed"] = box_quality(pred.numpy(), suppress_duplicates(pred, pres, iou_threshold=SUPPRESS_IOU).numpy(),
                                    gt["visible"], gt["present"], image_size=cam.width, metres_per_unit=mx)
    return out


def merged_quality(task: str, encoder, index: dict, episodes: int, steps: int, seed: int) -> dict:
    """Box quality of what SlotsToBoxes gives the agent: one (union) box per object group, against the simulator
    (both ground truths, as :func:`task_quality`)."""
    from bbhgg.transforms.perception import SlotsToBoxes

    roll = task_rollout(task, encoder, episodes, steps, seed)
    gt = task_ground_truth(task, roll)
    cam, mx = _metres_per_unit(task)
    t = SlotsToBoxes(index["object_slots"], index["obstacle_groups"], cam)
    groups = [index["object_slots"], *index["obstacle_groups"]]
    boxes = torch.stack([t._union(roll["slot_boxes"], roll["slot_presence"], g)[0] for g in groups], -2)
    pres = torch.stack([roll["slot_presence"][..., g].amax(-1) for g in groups], -1)
    boxes, pres = boxes.reshape(-1, len(groups), 4).numpy(), pres.reshape(-1, len(groups)).numpy()
    return {which: box_quality(boxes, pres, gt[which], gt["present"], image_size=cam.width, metres_per_unit=mx)
            for which in ("visible", "footprint")}


def index_check(task: str, encoder, seed: int, episodes: int = 10, steps: int = 50) -> dict:
    keys = ("object_box", "obstacle_boxes")
    a = slot_rollouts(task, encoder, episodes=episodes, steps=steps, random_actions=False, seed=seed, keys=keys)
    b = slot_rollouts(task, encoder, episodes=episodes, steps=steps, random_actions=True, seed=seed, keys=keys)
    r = infer_indices(a["slot_boxes"][..., :2], a["slot_presence"], b["slot_boxes"][..., :2],
                      boxes=torch.cat([a["slot_boxes"], b["slot_boxes"]]))
    cam = make_env(task, 1).camera
    # truth: the slot nearest each simulator object on average over both phases' frames
    slots = torch.cat([a["slot_boxes"], b["slot_boxes"]]).reshape(-1, a["slot_boxes"].shape[-2], 4)[..., :2]
    objs = torch.cat([torch.cat([a["object_box"].unsqueeze(-2), a["obstacle_boxes"]], -2),
                      torch.cat([b["object_box"].unsqueeze(-2), b["obstacle_boxes"]], -2)])
    objs = cam.world_box_to_normalized(objs.double()).reshape(-1, objs.shape[-2], 4)[..., :2].float()
    dist = (slots[:, :, None] - objs[:, None]).norm(dim=-1).mean(0)                      # [K, 1 + k]
    from scipy.optimize import linear_sum_assignment

    rows, cols = linear_sum_assignment(dist.numpy())
    truth = {int(c): int(s) for s, c in zip(rows, cols)}
    true_obj, true_obst = truth.get(0), sorted(truth[c] for c in range(1, objs.shape[-2]) if c in truth)
    # correct: the puck's group holds the puck's slot, and each obstacle group holds exactly one true obstacle slot
    hits = [sorted(set(g) & set(true_obst)) for g in r.obstacle_groups]
    correct = (true_obj in r.object_slots and len(r.obstacle_groups) == len(true_obst)
               and all(len(h) == 1 for h in hits) and sorted(h[0] for h in hits) == true_obst)
    return {"task": task, "seed": seed, "object_slot": r.object_slot, "object_slots": r.object_slots,
            "obstacle_groups": r.obstacle_groups, "obstacle_slots": r.obstacle_slots,
            "true_object_slot": true_obj, "true_obstacle_slots": true_obst, "correct": bool(correct),
            "shift": [round(s, 4) for s in r.shift], "presence": [round(p, 3) for p in r.mean_presence]}


def encoder_cost(encoder, n_envs: int, rounds: int) -> float:
    t = BboxEncoderTransform(encoder)
    env = make_env("FetchMovingCom", n_envs, from_pixels=True, seed=0, nthread=1)
    pixels = env.reset()["pixels"]
    env.close()
    td = TensorDict({"pixels": pixels}, [n_envs])
    for _ in range(3):
        t._call(td)
    times = []
    for _ in range(rounds):
        t0 = time.perf_counter()
        for _ in range(10):
            t._call(td)
        times.append((time.perf_counter() - t0) / 10)
    return statistics.median(times) * 1000 / n_envs


def generation_seconds(n: int) -> float:
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        generate_dataset(Path(tmp) / "g", n, seed=123, progress=False)
        return (time.perf_counter() - t0) * 38_400 / n


def mask_pass_seconds(monet, ds: ObjectDataset, n: int, total: int = 19_200) -> float:
    """MONet's mask pass over the BboxEncoder's training images, re-measured on ``n`` images, scaled to ``total``."""
    images = torch.from_numpy(np.array(ds.images[:n]))
    t0 = time.perf_counter()
    with torch.no_grad():
        for i in range(0, n, 64):
            monet.masks(images_to_float(images[i:i + 64])).mul(255).round().to(torch.uint8)
    return (time.perf_counter() - t0) * total / n


def read_summary(path: Path) -> dict:
    return json.loads(path.read_text()) if path.exists() else {}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--cache", default=".cache/perception", help="the perception cache folder")
    ap.add_argument("--bbox", default=None, help="BboxEncoder training folder (bbox_encoder.pt, summary.json); "
                    "default <cache>/bbox")
    ap.add_argument("--monet", default=None, help="MONet training folder (monet.pt, summary.json); "
                    "default <cache>/monet")
    ap.add_argument("--dataset", default=".cache/datasets/objects64")
    ap.add_argument("--holdout", type=int, default=1280, help="the dataset tail neither model trained on")
    ap.add_argument("--dataset-images", type=int, default=1280)
    ap.add_argument("--episodes", type=int, default=16, help="task episodes (batched envs) for the box quality")
    ap.add_argument("--steps", type=int, default=50)
    ap.add_argument("--seeds", type=int, default=5, help="index-inference seeds per task")
    ap.add_argument("--gen-images", type=int, default=1024)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--quick", action="store_true", help="small numbers, for a smoke test")
    args = ap.parse_args()
    if args.quick:
        args.dataset_images, args.episodes, args.steps, args.seeds, args.gen_images = 128, 2, 10, 1, 64
    torch.set_num_threads(args.threads)
    cache = Path(args.cache)
    from bbhgg.perception.shipped import SHIPPED_ENCODER

    bbox_dir = Path(args.bbox) if args.bbox else cache / "bbox"
    encoder_file = bbox_dir / "bbox_encoder.pt"
    if not args.bbox and not encoder_file.exists():
        encoder_file = SHIPPED_ENCODER
    monet_dir = Path(args.monet) if args.monet else cache / "monet"
    encoder = load_bbox_encoder(encoder_file)
    monet = load_monet(monet_dir / "monet.pt") if (monet_dir / "monet.pt").exists() or args.monet else None
    ds = ObjectDataset(args.dataset) if Path(args.dataset).exists() else None
    print(f"encoder {encoder_file}; MONet {monet_dir / 'monet.pt' if monet is not None else '- (not found)'}; "
          f"dataset {args.dataset if ds is not None else '- (not found)'}", flush=True)

    t0 = time.perf_counter()
    dq = dataset_quality(monet, encoder, ds, args.holdout, args.dataset_images) if ds is not None else None
    tq = {task: task_quality(task, encoder, args.episodes, args.steps, seed=2000 + i) for i, task in enumerate(TASKS)}
    idx = [index_check(task, encoder, seed=100 + s, steps=args.steps) for task in TASKS for s in range(args.seeds)]
    first = {r["task"]: r for r in reversed(idx)}
    mq = {task: merged_quality(task, encoder, first[task], args.episodes, args.steps, seed=2000 + i)
          for i, task in enumerate(TASKS)}
    cost = encoder_cost(encoder, 32, rounds=15)
    gen_s = generation_seconds(args.gen_images)
    monet_s = read_summary(monet_dir / "summary.json").get("wall_clock_s", float("nan"))
    bbox_sum = read_summary(bbox_dir / "summary.json")
    mask_s = mask_pass_seconds(monet, ds, args.gen_images) if monet is not None and ds is not None else float("nan")
    # a fine-tuned encoder (train_bbox_encoder.py init=...) counts the training of its start as well
    bbox_s = bbox_sum.get("wall_clock_s_total", bbox_sum.get("wall_clock_s", float("nan"))) + mask_s

    print(f"# perception quality — {machine()} — threads {args.threads}")
    print(f"{'set':32s} {'centre px':>9s} {'centre mm':>9s} {'half px':>8s} {'half mm':>8s} {'IoU':>6s} "
          f"{'prec':>6s} {'recall':>6s} {'F1':>6s} {'n':>6s}")

    def row(name, q):
        mm = lambda k: f"{q[k] * 1000:9.1f}" if k in q else f"{'-':>9s}"  # noqa: E731
        print(f"{name:32s} {q['center_error_px']:9.2f} {mm('center_error_m')} {q['half_size_error_px']:8.2f} "
              f"{mm('half_size_error_m')[1:]} {q['iou']:6.3f} {q['precision']:6.3f} {q['recall']:6.3f} "
              f"{q['presence_f1']:6.3f} {q['tp'] + q['fn']:6d}")

    if dq is not None:
        row("dataset (held out)", dq)
        row("dataset, dup. suppressed", dq["suppressed"])
    for task, q in tq.items():
        row(f"{task[5:]} visible, dup. suppr.", q["suppressed"])
    for which in ("visible", "footprint"):
        for task, q in tq.items():
            row(f"{task[5:]} {which}", q[which])
        for task, q in mq.items():
            row(f"{task[5:]} merged {which}", q[which])
    print("per object (tasks, visible boxes; median signed errors pred - true, px: centre dx dy, half dhx dhy):")
    for task, q in tq.items():
        colours = {(0.0, 0.0, 1.0, 1.0): "blue", (0.5, 0.0, 0.5, 1.0): "purple", (0.8, 0.8, 0.0, 1.0): "yellow"}
        names = ["puck"] + [colours.get(tuple(o.rgba), f"obstacle {j}") for j, o in enumerate(get_task(task).obstacles)]
        for name, o, f in zip(names, q["visible"]["objects"], q["footprint"]["objects"]):
            print(f"  {task[5:]:16s} {name:7s} tp {o['tp']:4d}/{o['n']:4d} centre {o['center_error_px']:5.2f} "
                  f"IoU {o['iou']:.3f} (footprint {f['iou']:.3f})  dx {o['dx_px']:+5.2f} dy {o['dy_px']:+5.2f} "
                  f"dhx {o['dhx_px']:+6.2f} dhy {o['dhy_px']:+5.2f}")
    if dq is not None and monet is not None:
        print(f"MONet foreground ARI (dataset, held out, {dq['images']} images): {dq['ari']:.3f}")
    for r in idx:
        print(f"index inference {r['task']:20s} seed {r['seed']}: object {r['object_slots']} obstacles "
              f"{r['obstacle_groups']} (truth {r['true_object_slot']} {r['true_obstacle_slots']}) "
              f"{'ok' if r['correct'] else 'WRONG'}")
    print(f"encoder cost: {cost:.3f} ms per frame at n_envs = 32 (one thread)")
    if math.isnan(monet_s + bbox_s):
        print(f"wall-clock: generation {gen_s:.0f} s (from {args.gen_images} images); MONet and BboxEncoder "
              f"training: no summary.json (the shipped encoder, or no training folder)")
    else:
        print(f"wall-clock: generation {gen_s:.0f} s (from {args.gen_images} images), MONet {monet_s:.0f} s, "
              f"BboxEncoder {bbox_s:.0f} s (incl. the MONet mask pass, {mask_s:.0f} s from {args.gen_images} "
              f"images); total {(gen_s + monet_s + bbox_s) / 60:.1f} min")
    print(f"(benchmark itself: {time.perf_counter() - t0:.0f} s)")

    def rounded(q):
        return {k: round(v, 4) if isinstance(v, float) else v for k, v in q.items() if k != "objects"} | {
            "objects": [{k: round(v, 3) if isinstance(v, float) else v for k, v in o.items()} for o in q["objects"]]}

    vis = [tq[t]["visible"] for t in TASKS]
    foot = [tq[t]["footprint"] for t in TASKS]
    figures = {
        "center_error_px": max(q["center_error_px"] for q in vis),         # the worst task, visible boxes
        "center_error_m": max(q["center_error_m"] for q in vis),
        "half_size_error_px": max(q["half_size_error_px"] for q in vis),
        "iou": min(q["iou"] for q in vis),
        # presence F1 of the slots BboxEncoderTransform(suppress_iou=0.5) gives (a second slot on an object
        # switched off); the raw slots' figure (one duplicate puck slot in most frames) beside it
        "presence_f1": min(tq[t]["suppressed"]["presence_f1"] for t in TASKS),
        "raw_presence_f1": min(q["presence_f1"] for q in vis),
        "footprint_center_error_px": max(q["center_error_px"] for q in foot),   # the same against the footprints
        "footprint_half_size_error_px": max(q["half_size_error_px"] for q in foot),
        "footprint_iou": min(q["iou"] for q in foot),
        "dataset_center_error_px": dq["center_error_px"] if dq else None, "dataset_iou": dq["iou"] if dq else None,
        "dataset_presence_f1": dq["presence_f1"] if dq else None,
        "ari": dq["ari"] if dq and monet is not None else None,
        # duplicate slots suppressed (BboxEncoderTransform(suppress_iou=0.5)), visible boxes, worst task
        "suppressed_presence_f1": min(tq[t]["suppressed"]["presence_f1"] for t in TASKS),
        "suppressed_center_error_px": max(tq[t]["suppressed"]["center_error_px"] for t in TASKS),
        "suppressed_iou": min(tq[t]["suppressed"]["iou"] for t in TASKS),
        "dataset_suppressed_presence_f1": dq["suppressed"]["presence_f1"] if dq else None,
        "encoder": encoder_file.name if encoder_file != SHIPPED_ENCODER else "shipped",
        "suppression_iou": SUPPRESS_IOU,
        "tasks_suppressed": {t: rounded(tq[t]["suppressed"]) for t in TASKS},
        "tasks": {t: rounded(q["visible"]) for t, q in tq.items()},
        "tasks_footprint": {t: rounded(q["footprint"]) for t, q in tq.items()},
        "merged_center_error_px": max(q["visible"]["center_error_px"] for q in mq.values()),
        "merged_iou": min(q["visible"]["iou"] for q in mq.values()),
        "merged_presence_f1": min(q["visible"]["presence_f1"] for q in mq.values()),
        "merged_footprint_center_error_px": max(q["footprint"]["center_error_px"] for q in mq.values()),
        "merged_footprint_iou": min(q["footprint"]["iou"] for q in mq.values()),
        "merged": {t: rounded(q["visible"]) for t, q in mq.items()},
        "index_inference_correct": all(r["correct"] for r in idx),
        "index_inference_runs": f"{sum(r['correct'] for r in idx)}/{len(idx)}",
        "encoder_ms_per_frame": cost, "generation_s": gen_s, "monet_train_s": monet_s, "bbox_train_s": bbox_s,
        "mask_pass_s": mask_s,
        "total_train_min": (gen_s + monet_s + bbox_s) / 60, "quick": args.quick,
        "machine": machine(),   # the CPU, its capability and the host's load over the run
    }
    emit({k: None if isinstance(v, float) and math.isnan(v) else v for k, v in figures.items()})   # JSON: null


if __name__ == "__main__":
    main()
