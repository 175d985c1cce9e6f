"""Roll out every task with a random policy and write what the top camera sees.

Per task: ``<task>.gif`` (the agent's 64 x 64 view, all envs side by side, one frame per step) and
``<task>.png`` (the scene as a person sees it from the top camera, with the arm, the table and the goal).

    python recipes/rollout.py                       # all tasks, into runs/rollout/
    python recipes/rollout.py tasks=[FetchPush] n_envs=2 out_dir=runs/scratch/gifs
"""
from __future__ import annotations

import os
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("LP_NUM_THREADS", "0")

import hydra  # noqa: E402
import numpy as np  # noqa: E402
import torch  # noqa: E402
from omegaconf import DictConfig  # noqa: E402
from PIL import Image  # noqa: E402

from bbhgg.envs import make_env  # noqa: E402


def tile(frames: np.ndarray, scale: int) -> np.ndarray:
    """[n, H, W, 3] -> one [H*scale, n*W*scale, 3] strip."""
    strip = np.concatenate(list(frames), axis=1)
    return strip.repeat(scale, axis=0).repeat(scale, axis=1)


def rollout_task(task: str, cfg: DictConfig, out: Path) -> dict:
    env = make_env(task, cfg.n_envs, seed=cfg.seed, from_pixels=True, pixel_size=cfg.pixel_size)
    torch.manual_seed(cfg.seed)
    t0 = time.perf_counter()
    td = env.reset()
    frames = [td["pixels"].numpy()]
    collisions = contacts = successes = 0
    for _ in range(env.horizon):
        td = env.step(td.set("action", env.action_spec.rand()))["next"]
        frames.append(td["pixels"].numpy())
        collisions += int(td["collision"].sum())
        contacts += int(td["contact"].sum())
    successes = int(td["is_success"].sum())
    seconds = time.perf_counter() - t0
    gif = [Image.fromarray(tile(f, cfg.gif_scale)) for f in frames]
    gif[0].save(out / f"{task}.gif", save_all=True, append_images=gif[1:], duration=int(1000 * env.control_dt * 2),
                loop=0)
    env.reset()
    Image.fromarray(np.concatenate(list(env.render_scene(size=cfg.scene_size)), axis=1)).save(out / f"{task}.png")
    env.close()
    return dict(task=task, steps=env.horizon * cfg.n_envs, seconds=round(seconds, 2), collision_steps=collisions,
                contact_steps=contacts, successes=successes)


@hydra.main(config_path="conf", config_name="rollout", version_base="1.3")
def main(cfg: DictConfig) -> None:
    out = Path(hydra.utils.to_absolute_path(cfg.out_dir))
    out.mkdir(parents=True, exist_ok=True)
    for task in cfg.tasks:
        r = rollout_task(task, cfg, out)
        print(f"{task:22s} {r['steps']:5d} env steps with pixels in {r['seconds']:6.2f} s | collision steps "
              f"{r['collision_steps']:4d} contact steps {r['contact_steps']:4d} | successes {r['successes']}"
              f" -> {out / task}.gif, .png", flush=True)


if __name__ == "__main__":
    main()
