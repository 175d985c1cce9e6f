"""Object index inference (paper Algorithm 1) for one task, and its obstacle regions (eq. 11-12).

    python recipes/index_inference.py task=FetchMovingCom            # writes .cache/perception/index/FetchMovingCom.json
    python recipes/index_inference.py task=FetchSlideObstacle seed=3 out=runs/scratch/slide.json

No-action and random-action rollouts (``episodes`` batched envs each, the same env seed) go through the trained
BboxEncoder; the present slots (mean presence > ``threshold``), the puck's slot (largest mean-position shift)
and the obstacles' slots are written to ``out`` together with the per-slot statistics and, unless
``regions_episodes=0``, the region each obstacle slot always occupies over random-action rollouts (table
metres; absent regions are null). ``SlotsToBoxes.from_index_file(out)`` reads the file.
"""
from __future__ import annotations

import json
import os
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("LP_NUM_THREADS", "0")

import hydra  # noqa: E402
import torch  # noqa: E402
from omegaconf import DictConfig  # noqa: E402

from bbhgg.perception import load_bbox_encoder  # noqa: E402
from bbhgg.perception._io import write_json_atomic  # noqa: E402
from bbhgg.pipeline.index_inference import encoder_obstacle_regions, index_inference  # noqa: E402


@hydra.main(config_path="conf/perception", config_name="index_inference", version_base="1.3")
def main(cfg: DictConfig) -> None:
    torch.set_num_threads(cfg.threads)
    out = Path(hydra.utils.to_absolute_path(cfg.out))
    try:
        encoder = load_bbox_encoder(hydra.utils.to_absolute_path(cfg.encoder))
    except (FileNotFoundError, ValueError) as e:
        raise SystemExit(str(e)) from None

    # --- Algorithm 1: no-action and random-action rollouts through the encoder -----------------------------
    t0 = time.perf_counter()
    result = index_inference(cfg.task, encoder, episodes=cfg.episodes, steps=cfg.steps, threshold=cfg.threshold,
                             seed=cfg.seed)
    record = {"task": cfg.task, **result.to_dict(), "episodes": cfg.episodes, "steps": cfg.steps, "seed": cfg.seed,
              "encoder": cfg.encoder}

    # --- obstacle regions (eq. 11-12) from the obstacle slots' boxes, in metres ---------------------------
    if cfg.regions_episodes > 0:
        regions = encoder_obstacle_regions(cfg.task, encoder, result, episodes=cfg.regions_episodes,
                                           steps=cfg.steps, seed=cfg.seed + 1)
        record["regions"] = [box.tolist() if ok else None for box, ok in zip(regions.boxes, regions.present)]
    record["seconds"] = time.perf_counter() - t0
    write_json_atomic(record, out)
    print(f"[index] {cfg.task}: object slot {result.object_slot}, obstacle slots {result.obstacle_slots} "
          f"(presence {[round(p, 3) for p in result.mean_presence]}, shift {[round(s, 4) for s in result.shift]})"
          f" -> {out}", flush=True)
    print(json.dumps(record), flush=True)


if __name__ == "__main__":
    main()
