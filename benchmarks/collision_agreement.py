"""How often the collision flag the agent is penalised on fires, against MuJoCo's puck-obstacle contacts (issue 6).

Bbox-HGG's penalty (eq. 14) fires on ``collision``: the 2-D overlap of the puck's and an obstacle's box, from the
BboxEncoder's boxes (the Real method: the simulator's footprint boxes). The paper's test criterion (Fig. 9) counts
MuJoCo ``contact`` steps instead. This measures, on the same frames, how the flags relate: per task,
``--n-envs`` episodes of a scripted pusher (goes behind the puck on the puck-goal line, then pushes along it, with
Gaussian noise on x, y; it drives the puck straight through the obstacles' lanes, so it meets them at every
phase of their motion), every frame rendered, and for the simulator's boxes and each given encoder:

* ``rate``: share of steps flagged; ``per_episode``: flagged steps per episode (``contact`` the same for contacts);
* ``precision`` / ``recall`` against ``contact`` (flagged steps with a contact / contact steps flagged);
* for the encoders, also ``precision_sim`` / ``recall_sim`` against the simulator-box flag, the share of frames
  where the encoder does not see the puck (``puck_unseen_rate``: its slots' presence <= 0.8, where ``collision``
  is off by definition) and the share of missed contacts that are such frames (``missed_puck_unseen``); and
  ``hold_precision`` / ``hold_recall``: the flag with the puck's last seen box held while the encoder does not see
  it (what ``SlotsToBoxes(hold_unseen=True)`` does); ``tops_*`` and ``tops_hold_*``: the same with each box
  mapped as the footprint of an object of the task's height (``SlotsToBoxes(obstacle_tops=...)``,
  ``method.box_heights=true``), without and with the hold; ``false_gap_px`` / ``tops_false_gap_px``: the median
  gap (pixels on the table plane; < 0: they overlap) between the simulator's puck and obstacle footprints on the
  steps flagged without a contact: how near a miss a false flag is; with ``--margins-px``, ``tops_hold_m<m>_*``:
  the ``tops_hold`` flag when the boxes must overlap by more than ``m`` pixels on both axes (a flag that ignores
  sub-pixel near misses, at the price of grazing contacts); ``simpuck_*`` and ``tops_simpuck_*``: the flag of the
  simulator's puck box against the encoder's obstacle boxes (``method.simulator_puck=true``,
  ``SlotsToBoxes(keep_object_box=True)``), without and with the heights, and ``simpuck_false_gap_px``.

An encoder is given as ``path.pt`` (its slot indices: the shipped ones) or ``path.pt:index_dir`` (an
index-inference folder of that encoder: the slot order is the encoder's own). Last line: one JSON object.

    MUJOCO_GL=egl LP_NUM_THREADS=0 python benchmarks/collision_agreement.py bbhgg/perception/assets/bbox_encoder.pt \\
        old/bbox_encoder.pt:old/index [--tasks FetchMovingObstacle ...] [--n-envs 32]
"""
from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("LP_NUM_THREADS", "0")
sys.path.insert(0, str(Path(__file__).resolve().parent))

import numpy as np  # noqa: E402
import torch  # noqa: E402
from _common import emit, machine  # noqa: E402
from tensordict import TensorDict  # noqa: E402

from bbhgg.envs import make_env  # noqa: E402
from bbhgg.envs.fetch import ACTION_SCALE  # noqa: E402
from bbhgg.geometry import boxes_overlap  # noqa: E402
from bbhgg.perception.shipped import SHIPPED_INDEX_DIR  # noqa: E402
from bbhgg.train.builder import box_heights  # noqa: E402
from bbhgg.transforms import BboxEncoderTransform, SlotsToBoxes  # noqa: E402

TASKS = ("FetchMovingObstacle", "FetchMovingCom", "FetchDoubleObstacle", "FetchSlideObstacle")


def pusher_rollout(task: str, n_envs: int, seed: int, sigma: float):
    """``n_envs`` episodes of the scripted pusher with pixels: the env's ``[n_envs, T]`` rollout and its camera."""
    env = make_env(task, n_envs, seed=seed, from_pixels=True)
    rng = np.random.default_rng(seed)
    radius = env.task.puck.size[0]                                  # cylinder radius (or box half extent x)
    pushing = np.zeros(n_envs, dtype=bool)

    def policy(td):
        grip = td["observation"][:, :3].numpy()
        puck, goal = td["achieved_goal"].numpy(), td["desired_goal"].numpy()
        d = goal[:, :2] - puck[:, :2]
        d /= np.linalg.norm(d, axis=1, keepdims=True) + 1e-9
        behind = puck[:, :2] - d * (radius + 0.03)
        gap = np.linalg.norm(behind - grip[:, :2], axis=1)
        pushing[:] = np.where(pushing, gap < 0.08, gap < 0.02)       # hysteresis: keep pushing unless far behind
        xy = np.where(pushing[:, None], 0.6 * d, np.clip((behind - grip[:, :2]) / ACTION_SCALE, -1, 1))
        xy = xy + rng.normal(0.0, sigma, xy.shape)
        xy[np.linalg.norm(goal[:, :2] - puck[:, :2], axis=1) < 0.03] = 0.0  # there: stop (no pushing off the table)
        z = np.clip((puck[:, 2:3] - grip[:, 2:3]) / ACTION_SCALE, -1, 1)
        a = np.concatenate([xy, z, np.zeros((n_envs, 1))], axis=1).clip(-1, 1)
        td["action"] = torch.as_tensor(a, dtype=torch.float32)
        return td

    td = env.rollout(env.horizon, policy, auto_reset=True, break_when_any_done=False)
    camera = env.camera
    env.close()
    return td, camera


def encode(frames: TensorDict, encoder: str) -> TensorDict:
    """The encoder's ``slot_boxes`` / ``slot_presence`` of every frame (``frames``: ``[E, T]``, with ``pixels``)."""
    enc = BboxEncoderTransform(encoder)
    with torch.no_grad():
        outs = [enc(TensorDict({"pixels": c["pixels"]}, c.batch_size)).select("slot_boxes", "slot_presence")
                for c in frames.reshape(-1).split(256)]
    return torch.cat(outs).reshape(frames.shape)


def encoder_collision(slots_td: TensorDict, camera, index_dir: Path, task: str,
                      heights: bool = False, margin: float = 0.0) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """The encoder-box ``collision`` flag of every frame (``slots_td``: :func:`encode`'s ``[E, T]`` output), whether
    the encoder sees the puck there (presence of its slots > the threshold; ``collision`` is off where it does not),
    and the flag with the puck's last seen box held while it is unseen (``hold``); with ``heights`` the boxes are
    the footprints of objects of the task's heights (``method.box_heights``); with ``margin`` (metres) > 0 both
    flags need an overlap deeper than ``margin`` on both axes."""
    slots = SlotsToBoxes.from_index_file(index_dir / f"{task}.json", camera=camera, collision_key="enc_collision",
                                         **(box_heights(task) if heights else {}))
    shape = slots_td.shape
    td = slots(slots_td.clone())
    visible = (td["slot_presence"][..., slots.object_slots] > slots.threshold).any(-1)
    t = torch.arange(shape[1]).expand(shape)
    last = torch.where(visible, t, torch.zeros_like(t)).cummax(dim=1).values      # the last frame it was seen
    seen = visible.gather(1, last)
    held = td["object_box"].gather(1, last[..., None].expand(*shape, 4))
    obstacles = td["obstacle_boxes"].clone()
    obstacles[..., 2:4] -= margin                  # |dc| <= h_a + h_b - margin: an overlap deeper than margin
    hold = boxes_overlap(held.unsqueeze(-2), obstacles).any(-1) & seen
    flag = boxes_overlap(td["object_box"].unsqueeze(-2), obstacles).any(-1) & visible
    if margin == 0:
        assert torch.equal(flag, td["enc_collision"][..., 0]), "the transform's flag is the boxes' overlap"
    return flag.reshape(-1), visible.reshape(-1), hold.reshape(-1)


def simulator_puck_collision(slots_td: TensorDict, frames: TensorDict, camera, index_dir: Path, task: str,
                             heights: bool = False) -> torch.Tensor:
    """The flag of the simulator's puck box (``frames``' ``object_box``) against the encoder's obstacle boxes, as
    ``SlotsToBoxes(keep_object_box=True)`` writes it (``method.simulator_puck=true``), of every frame."""
    slots = SlotsToBoxes.from_index_file(index_dir / f"{task}.json", camera=camera, collision_key="enc_collision",
                                         keep_object_box=True, **(box_heights(task) if heights else {}))
    td = slots(slots_td.clone().set("object_box", frames["object_box"].clone()))
    return td["enc_collision"][..., 0].reshape(-1)


def false_flag_gap_px(flag: torch.Tensor, contact: torch.Tensor, frames: TensorDict, camera) -> float:
    """Median gap in pixels between the simulator's puck box and its nearest obstacle box where ``flag`` fires
    without a contact (per obstacle the larger of the two axes' gaps; < 0 where the boxes overlap)."""
    obj = frames["object_box"].reshape(-1, 1, 4)
    obs = frames["obstacle_boxes"].reshape(obj.shape[0], -1, 4)
    gap = ((obj[..., :2] - obs[..., :2]).abs() - obj[..., 2:] - obs[..., 2:]).amax(-1).amin(-1)
    false = flag & ~contact
    return gap[false].median().item() / camera.metres_per_pixel() if false.any() else float("nan")


def agreement(flag: torch.Tensor, ref: torch.Tensor) -> tuple[float, float]:
    """(precision, recall) of ``flag`` against ``ref`` (NaN where undefined)."""
    tp = (flag & ref).sum().item()
    return (tp / flag.sum().item() if flag.any() else float("nan"),
            tp / ref.sum().item() if ref.any() else float("nan"))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("encoders", nargs="*", default=["bbhgg/perception/assets/bbox_encoder.pt"],
                    help="path.pt or path.pt:index_dir")
    ap.add_argument("--tasks", nargs="+", default=list(TASKS))
    ap.add_argument("--n-envs", type=int, default=32)
    ap.add_argument("--sigma", type=float, default=0.3, help="action noise of the pusher on x, y")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--margins-px", type=float, nargs="*", default=[],
                    help="also the tops_hold flag needing an overlap deeper than these many pixels")
    args = ap.parse_args()
    torch.set_num_threads(1)
    encoders = []
    for spec in args.encoders:
        path, _, index = spec.partition(":")
        encoders.append((path, Path(index) if index else SHIPPED_INDEX_DIR))
    t0 = time.perf_counter()
    results = {}
    for task in args.tasks:
        td, camera = pusher_rollout(task, args.n_envs, args.seed, args.sigma)
        frames = td["next"]
        contact, sim = frames["contact"][..., 0].reshape(-1), frames["collision"][..., 0].reshape(-1)
        n = args.n_envs
        row = {"contact": {"rate": contact.float().mean().item(), "per_episode": contact.sum().item() / n},
               "sim_boxes": {"rate": sim.float().mean().item(), "per_episode": sim.sum().item() / n}}
        row["sim_boxes"]["precision"], row["sim_boxes"]["recall"] = agreement(sim, contact)
        for path, index in encoders:
            encoded = encode(frames, path)
            flag, visible, hold = encoder_collision(encoded, camera, index, task)
            r = {"rate": flag.float().mean().item(), "per_episode": flag.sum().item() / n}
            missed = contact & ~flag                   # contacts the penalty does not see: is the puck unseen there?
            r["missed_puck_unseen"] = (missed & ~visible).sum().item() / max(1, missed.sum().item())
            r["puck_unseen_rate"] = (~visible).float().mean().item()
            r["hold_precision"], r["hold_recall"] = agreement(hold, contact)
            r["precision"], r["recall"] = agreement(flag, contact)
            r["precision_sim"], r["recall_sim"] = agreement(flag, sim)
            tops, _, tops_hold = encoder_collision(encoded, camera, index, task, heights=True)
            r["tops_precision"], r["tops_recall"] = agreement(tops, contact)
            r["tops_hold_precision"], r["tops_hold_recall"] = agreement(tops_hold, contact)
            r["false_gap_px"] = false_flag_gap_px(flag, contact, frames, camera)
            r["tops_false_gap_px"] = false_flag_gap_px(tops, contact, frames, camera)
            simpuck = simulator_puck_collision(encoded, frames, camera, index, task)
            r["simpuck_precision"], r["simpuck_recall"] = agreement(simpuck, contact)
            r["simpuck_false_gap_px"] = false_flag_gap_px(simpuck, contact, frames, camera)
            tops_simpuck = simulator_puck_collision(encoded, frames, camera, index, task, heights=True)
            r["tops_simpuck_precision"], r["tops_simpuck_recall"] = agreement(tops_simpuck, contact)
            for m in args.margins_px:
                _, _, held = encoder_collision(encoded, camera, index, task, heights=True,
                                               margin=m * camera.metres_per_pixel())
                r[f"tops_hold_m{m:g}_precision"], r[f"tops_hold_m{m:g}_recall"] = agreement(held, contact)
            row[path] = r
        results[task] = {src: {k: round(v, 3) for k, v in r.items()} for src, r in row.items()}
        print(task, flush=True)
        for src, r in results[task].items():
            print(f"  {src}: " + ", ".join(f"{k} {v}" for k, v in r.items()), flush=True)
    emit({"benchmark": "collision_agreement", "n_envs": args.n_envs, "sigma": args.sigma, "seed": args.seed,
          "results": results, "seconds": round(time.perf_counter() - t0, 1), "machine": machine()})


if __name__ == "__main__":
    main()
