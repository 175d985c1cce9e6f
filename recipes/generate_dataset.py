"""Render the object dataset (paper Table I) into a cache folder; resumable, with a progress line.

    python recipes/generate_dataset.py                     # 38 400 images, 64 x 64, into .cache/datasets/objects64
    python recipes/generate_dataset.py n=1000 out=.cache/datasets/small  # a small one
    python recipes/generate_dataset.py edge_fraction=0.25 rect_max_half_length=0.28 out=.cache/datasets/objects64_edge
                                                           # objects touching / crossing the picture edge (not Table I)
"""
from __future__ import annotations

import os
import time

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("LP_NUM_THREADS", "0")

import hydra  # noqa: E402
from omegaconf import DictConfig  # noqa: E402

from bbhgg.perception import generate_dataset  # noqa: E402


@hydra.main(config_path="conf", config_name="dataset", version_base="1.3")
def main(cfg: DictConfig) -> None:
    out = hydra.utils.to_absolute_path(cfg.out)
    t0 = time.perf_counter()
    try:
        ds = generate_dataset(out, cfg.n, seed=cfg.seed, size=cfg.size, chunk=cfg.chunk,
                              edge_fraction=float(cfg.edge_fraction),
                              rect_max_half_length=float(cfg.rect_max_half_length))
    except ValueError as e:
        raise SystemExit(str(e)) from None
    print(f"{len(ds)} images in {out} ({time.perf_counter() - t0:.1f} s this run)", flush=True)


if __name__ == "__main__":
    main()
