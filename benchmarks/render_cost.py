"""Milliseconds per 64 x 64 top-view frame: the env's renderer against one drawing into the model's offscreen buffer.

``TopViewRenderer`` (``bbhgg/envs/render.py``) makes its GL context with an offscreen buffer of its own image size.
Before, the context took the model's (``visual/global`` ``offwidth`` x ``offheight``: 1024 x 1024, which the largest
view may need), and llvmpipe spends part of each frame on the size of that buffer. Per task, both renderers draw
the same states (``--envs`` envs after each of ``--steps`` random-action steps, from ``FetchObstacleEnv``), timed
round-robin in blocks of all those frames (``--rounds``, the median), and every frame of the two is compared
bit for bit. ``render_speedup`` = the model-buffer renderer's time over the own-buffer renderer's, worst task;
``identical_frames`` whether every frame of every task was equal.

    MUJOCO_GL=egl LP_NUM_THREADS=0 python benchmarks/render_cost.py [--tasks ...] [--envs 50] [--steps 20] [--rounds 7]
"""
from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("LP_NUM_THREADS", "0")
sys.path.insert(0, str(Path(__file__).parent))

import mujoco  # noqa: E402
import numpy as np  # noqa: E402
import torch  # noqa: E402
from _common import emit, interleaved, machine  # noqa: E402

from bbhgg.envs import make_env, task_names  # noqa: E402
from bbhgg.envs.render import TopViewRenderer  # noqa: E402


def model_buffer_renderer(model, size: int) -> TopViewRenderer:
    """A ``TopViewRenderer`` whose context has the model's offscreen buffer (the renderer before the change)."""
    r = TopViewRenderer(model, size, size)
    r._renderer.close()
    r._renderer = mujoco.Renderer(model, size, size)
    return r


def bench(task: str, envs: int, steps: int, rounds: int, size: int) -> dict:
    env = make_env(task, envs, seed=0)
    gen = torch.Generator().manual_seed(0)
    td, states = env.reset(), []
    for _ in range(steps):        # random-action states: arm, puck and obstacles where training takes them
        td["action"] = torch.rand(envs, 4, generator=gen) * 2 - 1
        td = env.step(td)["next"]
        states.append((env._qpos.copy(), env._mocap_pos.copy()))
    own, model_buffer = TopViewRenderer(env.model, size, size), model_buffer_renderer(env.model, size)
    identical = all(np.array_equal(own.render(q, m), model_buffer.render(q, m)) for q, m in states)

    def frames(renderer):
        return lambda: [renderer.render(q, m) for q, m in states]

    sec = interleaved({"own": frames(own), "model": frames(model_buffer)}, repeat=1, rounds=rounds)
    n = envs * steps
    own.close(), model_buffer.close()
    return {"own_ms_per_frame": sec["own"] / n * 1e3, "model_buffer_ms_per_frame": sec["model"] / n * 1e3,
            "speedup": sec["model"] / sec["own"], "identical": identical,
            "model_buffer": [int(env.model.vis.global_.offwidth), int(env.model.vis.global_.offheight)]}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--tasks", nargs="*", default=task_names())
    p.add_argument("--envs", type=int, default=50, help="frames per step (the training cycle's envs)")
    p.add_argument("--steps", type=int, default=20)
    p.add_argument("--rounds", type=int, default=7)
    p.add_argument("--size", type=int, default=64, help="image size, pixels")
    args = p.parse_args()
    torch.set_num_threads(1)
    results = {}
    print(f"{'task':22s} {'own ms':>8s} {'model-buffer ms':>16s} {'speedup':>8s} identical")
    for task in args.tasks:
        r = bench(task, args.envs, args.steps, args.rounds, args.size)
        results[task] = r
        print(f"{task:22s} {r['own_ms_per_frame']:8.3f} {r['model_buffer_ms_per_frame']:16.3f} {r['speedup']:8.2f} "
              f"{r['identical']}", flush=True)
    worst = min(results, key=lambda t: results[t]["speedup"])
    emit({"benchmark": "render_cost", "render_speedup": results[worst]["speedup"], "render_speedup_task": worst,
          "identical_frames": all(r["identical"] for r in results.values()), "envs": args.envs, "steps": args.steps,
          "rounds": args.rounds, "size": args.size, "results": results, "machine": machine()})


if __name__ == "__main__":
    main()
