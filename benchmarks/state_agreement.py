"""What the policy's state extension (eq. 13) reads from the encoder's boxes, against the simulator's (issue 6).

Bbox-HGG's policy sees ``obstacle_features`` computed from the BboxEncoder's boxes; the Real method computes them
from the simulator's. Per task, ``--n-envs`` episodes of the scripted pusher of ``collision_agreement.py`` (it
meets the obstacles at every phase and, on the low-friction tasks, often pushes the puck off the table), every
frame rendered, and per feature group of :data:`~bbhgg.transforms.state.OBSTACLE_FEATURE_LAYOUT`:

* ``err_median`` / ``err_p90``: absolute error of the encoder's features against the simulator's, on the frames
  where the encoder sees the puck;
* ``std_sim``: the features' std over all frames from the simulator's boxes (what Real's normaliser sees);
  ``std_encoder``: the same from the encoder's boxes, over all frames (what Bbox-HGG's running normaliser sees:
  an unseen puck sits at ``NOT_VISIBLE_BOX``, ~140 m from every obstacle); ``std_encoder_capped``: with the
  distances capped at ``--max-distance`` (``method.max_obstacle_distance``);
* ``cm_in_std_units``: what one centimetre of distance is after the normaliser (``0.01 / std``), uncapped and
  capped: the resolution the policy has on the puck-obstacle gaps;
* ``simpuck_err_median`` / ``simpuck_err_p90`` / ``std_simpuck``: the same error (on every frame) and std for the
  features of the simulator's puck box against the encoder's obstacle boxes (``method.simulator_puck=true``).

The encoder's obstacles are matched to the env's first (``obstacle_order``; an index file may list them in
another order, which the policy does not mind). Also the share of frames where the encoder does not see the puck
(``puck_unseen_rate``) and the share of those with the puck still on the table (``unseen_on_table``). With
``--checkpoint`` (a run's ``latest-*``/``best-*`` folder) it prints that run's normaliser std of the distance
features, the same quantity in a real run. Last line: one JSON object.

    MUJOCO_GL=egl LP_NUM_THREADS=0 python benchmarks/state_agreement.py [--tasks FetchSlideObstacle ...] \\
        [--n-envs 32] [--max-distance 1.0] [--checkpoint runs/<task>/<label>/seed0/latest-000003]
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("LP_NUM_THREADS", "0")
sys.path.insert(0, str(Path(__file__).resolve().parent))

import torch  # noqa: E402
from scipy.optimize import linear_sum_assignment  # noqa: E402
from _common import emit, machine  # noqa: E402
from collision_agreement import TASKS, encode, pusher_rollout  # noqa: E402

from bbhgg.envs.tasks import get_task  # noqa: E402
from bbhgg.perception.shipped import SHIPPED_INDEX_DIR  # noqa: E402
from bbhgg.transforms import SlotsToBoxes  # noqa: E402
from bbhgg.transforms.state import OBSTACLE_FEATURE_LAYOUT, feature_size, obstacle_features  # noqa: E402

DISTANCES = slice(4, 9)   # min_dist and the four corner distances in one obstacle's block


def features(td, obj_key: str, boxes_key: str, dt: float, max_distance: float | None = None) -> torch.Tensor:
    """``[E, T, k, F]`` features of a rollout's ``next`` boxes, the velocity from the previous frame (0 at t = 0)."""
    obj, boxes = td[obj_key], td[boxes_key]
    prev = torch.cat([boxes[:, :1], boxes[:, :-1]], 1)
    f = obstacle_features(obj, boxes, prev, dt, max_distance=max_distance)
    return f.unflatten(-1, (boxes.shape[-2], feature_size()))


def checkpoint_distance_std(folder: Path) -> dict:
    """A run's normaliser std of its distance features (the last inputs are ``obstacle_features``)."""
    from bbhgg.train.checkpoint import load_checkpoint

    state, _ = load_checkpoint(folder.parent, folder.name)         # checked against its manifest, no pickle
    std, mean = state["loss"]["normalizer.norm.std"], state["loss"]["normalizer.norm.mean"]
    cfg = json.loads((folder.parent / "config.json").read_text())
    if not cfg["method"].get("state_extension"):
        raise ValueError(f"{folder}: the run has no state extension (method.state_extension is false)")
    k = len(get_task(cfg["task"]["name"]).obstacles)
    f = std[-k * feature_size():].reshape(k, -1)[:, DISTANCES]
    m = mean[-k * feature_size():].reshape(k, -1)[:, DISTANCES]
    return {"checkpoint": str(folder), "task": cfg["task"]["name"], "count": float(state["loss"]["normalizer.norm.count"]),
            "distance_std": [round(v, 3) for v in f.flatten().tolist()],
            "distance_mean": [round(v, 3) for v in m.flatten().tolist()]}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--tasks", nargs="+", default=list(TASKS))
    ap.add_argument("--n-envs", type=int, default=32)
    ap.add_argument("--sigma", type=float, default=0.3, help="action noise of the pusher on x, y")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--max-distance", type=float, default=1.0)
    ap.add_argument("--checkpoint", type=Path, nargs="*", default=[])
    args = ap.parse_args()
    torch.set_num_threads(1)
    t0 = time.perf_counter()
    runs = [checkpoint_distance_std(c) for c in args.checkpoint]    # first: a live run rotates its checkpoints
    for r in runs:
        print(r, flush=True)
    results = {}
    for task in args.tasks:
        td, camera = pusher_rollout(task, args.n_envs, args.seed, args.sigma)
        frames = td["next"]
        dt = get_task(task).control_dt
        slots = SlotsToBoxes.from_index_file(SHIPPED_INDEX_DIR / f"{task}.json", camera=camera, collision_key=None)
        enc = slots(encode(frames, "bbhgg/perception/assets/bbox_encoder.pt"))
        visible = (enc["slot_presence"][..., slots.object_slots] > slots.threshold).any(-1)
        # the index file's obstacle order need not be the env's (FetchMovingCom's is a permutation of it): match
        # the encoder's obstacles to the simulator's by their median centre distance
        d = (frames["obstacle_boxes"][..., :, None, :2] - enc["obstacle_boxes"][..., None, :, :2]).norm(dim=-1)
        _, order = linear_sum_assignment(d.flatten(0, 1).median(0).values.numpy())
        enc["obstacle_boxes"] = enc["obstacle_boxes"][..., torch.as_tensor(order), :]
        sim = features(frames, "object_box", "obstacle_boxes", dt)
        free = features(enc, "object_box", "obstacle_boxes", dt)
        capped = features(enc, "object_box", "obstacle_boxes", dt, args.max_distance)
        simpuck = features(enc.clone().set("object_box", frames["object_box"]), "object_box", "obstacle_boxes", dt)
        table_z = frames["achieved_goal"][..., 2][visible].median()       # the puck's height on the table
        row = {"puck_unseen_rate": (~visible).float().mean().item(),
               "unseen_on_table": ((~visible) & (frames["achieved_goal"][..., 2] > table_z - 0.02)).float().sum().item()
               / max(1, (~visible).sum().item())}
        for name, sl in OBSTACLE_FEATURE_LAYOUT:
            err = (sim[..., sl] - free[..., sl]).abs()[visible]
            r = {"err_median": err.median().item(), "err_p90": err.quantile(0.9).item(),
                 "std_sim": sim[..., sl].std().item(), "std_encoder": free[..., sl].std().item(),
                 "std_encoder_capped": capped[..., sl].std().item()}
            err_simpuck = (sim[..., sl] - simpuck[..., sl]).abs().flatten()
            r.update(simpuck_err_median=err_simpuck.median().item(), simpuck_err_p90=err_simpuck.quantile(0.9).item(),
                     std_simpuck=simpuck[..., sl].std().item())
            if name in ("min_dist", "corner_dist"):
                r["cm_in_std_units"] = 0.01 / r["std_encoder"]
                r["cm_in_std_units_capped"] = 0.01 / r["std_encoder_capped"]
                r["cm_in_std_units_sim"] = 0.01 / r["std_sim"]
            row[name] = {k: round(v, 4) for k, v in r.items()}
        row["obstacle_order"] = [int(i) for i in order]      # encoder obstacle of each env obstacle
        results[task] = {k: (round(v, 3) if isinstance(v, float) else v) for k, v in row.items()}
        print(task, flush=True)
        for k, v in results[task].items():
            print(f"  {k}: {v}", flush=True)
    emit({"benchmark": "state_agreement", "n_envs": args.n_envs, "sigma": args.sigma, "seed": args.seed,
          "max_distance": args.max_distance, "results": results, "checkpoints": runs,
          "seconds": round(time.perf_counter() - t0, 1), "machine": machine()})


if __name__ == "__main__":
    main()
