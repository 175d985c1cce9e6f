"""Render the picture of each task shown in docs/tasks.md (the project's own renderer).

Left: the scene from the top camera as a person sees it (arm, table, goal marker in red); right: the agent's
64 x 64 ``pixels`` of the same state, upscaled. Written to ``docs/img/<task>.png``.

    MUJOCO_GL=egl python docs/make_task_figures.py
"""
from __future__ import annotations

import os
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("LP_NUM_THREADS", "0")

import numpy as np  # noqa: E402
import torch  # noqa: E402
from PIL import Image  # noqa: E402

from bbhgg.envs import make_env, task_names  # noqa: E402

SIZE = 256


def main() -> None:
    out = Path(__file__).parent / "img"
    out.mkdir(exist_ok=True)
    for task in task_names():
        env = make_env(task, 1, seed=1, from_pixels=True)
        td = env.reset()
        for _ in range(8):  # let the obstacles move off the centre
            td = env.step(td.set("action", torch.zeros(1, 4)))["next"]
        scene = env.render_scene(size=SIZE)[0]
        pixels = td["pixels"][0].numpy().repeat(SIZE // env.pixel_size, 0).repeat(SIZE // env.pixel_size, 1)
        gap = np.full((SIZE, 8, 3), 255, dtype=np.uint8)
        Image.fromarray(np.concatenate([scene, gap, pixels], axis=1)).save(out / f"{task}.png", optimize=True)
        print(out / f"{task}.png")


if __name__ == "__main__":
    main()
