"""Env steps per second of every task at n_envs in {1, 8, 32}, with and without pixels, beside raw MuJoCo.

For each task and n_envs, three variants are timed round-robin in the same run:

* ``env``: ``FetchObstacleEnv.step`` (TorchRL tensordicts in and out, obstacle motion, mocap control, 20
  substeps on ``mujoco.batch.Batch``, observations, boxes, collisions, contacts);
* ``pixels``: the same with ``from_pixels=True`` (64 x 64 top view of every env every step);
* ``raw``: a bare Python loop of ``mujoco.mj_step(model, data, nstep=n_substeps)`` over ``n_envs`` ``MjData`` of
  the same model started from the env's reset states, nothing else (one thread: what a hand-written env loop
  costs). Its arm holds still, so it makes fewer contacts than the env's randomly moving arm: a cheap baseline;
* ``raw_batch``: ``mujoco.batch.Batch.step(nstep=n_substeps)`` alone on the same states (the env's engine with
  nothing around it), so ``env_vs_raw_batch`` is the env's own overhead.

* ``batch_step``: the honest baseline, ``mujoco.batch.Batch.step(nstep=n_substeps)`` of the same scene at the env's
  thread count, applying the same actions the same way (the arm's mocap target at the gripper plus
  ``ACTION_SCALE * a``) with the obstacles' mocap following the env's own recorded path, from the env's reset
  states: the physics the env runs, with only the minimal Python a hand-written loop needs around it.

``env_vs_batch_step`` (the headline; target at least 0.85 on every task) is the worst task's env/batch_step ratio
of steps per second without pixels over n_envs = 32 and the training size 50 (``env_vs_batch_step_per_task``
gives both sizes; n_envs = 1 and 8 are in ``results``); ``env_vs_raw_mujoco`` is the same against the one-thread
``raw`` loop (a weaker baseline, kept for the record).
``pixel_ms_per_frame`` is (pixels - env) time per rendered frame. Each variant is timed in blocks of
``max(8, 320 // n_envs)`` batched steps, 7 rounds round-robin (the median); ``--sizes 32 50`` times the headline's
sizes alone.

    MUJOCO_GL=egl LP_NUM_THREADS=0 python benchmarks/env_throughput.py [--quick] [--sizes 32 50]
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
import mujoco.batch  # noqa: E402
import numpy as np  # noqa: E402
import torch  # noqa: E402
from _common import emit, interleaved, machine  # noqa: E402

from bbhgg.envs import make_env, task_names  # noqa: E402
from bbhgg.envs.fetch import _QUAT_DELTA, ACTION_SCALE, quat_normalize  # noqa: E402


def bench(task: str, n: int, steps: int, rounds: int) -> dict:
    env = make_env(task, n, seed=0)
    penv = make_env(task, n, seed=0, from_pixels=True)
    model = env.model
    state0 = env.reset()  # the raw loop starts from the env's reset states (arm at its start pose, puck, goal)
    datas = [env._batch.get_data(i) for i in range(n)]
    del state0
    gen = torch.Generator().manual_seed(0)
    actions = [torch.rand(n, 4, generator=gen) * 2 - 1 for _ in range(64)]
    state = {"env": env.reset(), "pixels": penv.reset(), "i": 0}

    def make_step(e, key):
        def run():
            td = state[key]
            for _ in range(steps):
                i = state["i"] = (state["i"] + 1) % 64
                td = e.step(td.set("action", actions[i]))["next"]
                if bool(td["done"][0]):
                    td = e.reset()
            state[key] = td
        return run

    nsub = env.task.n_substeps

    def raw():
        for _ in range(steps):
            for d in datas:
                mujoco.mj_step(model, d, nsub)

    batch = mujoco.batch.Batch(model, nsim=n, nthread=min(n, os.cpu_count() or 1), persistent=True)
    for name in ("qpos", "qvel", "mocap_pos", "mocap_quat"):
        batch.bind(name)[:] = np.stack([getattr(d, name) for d in datas])
    batch.forward()

    def raw_batch():
        for _ in range(steps):
            batch.step(nstep=nsub)

    # the honest baseline: the same scene, threads and actions on a bare Batch; the obstacles follow the path the
    # env gives them (recorded from a twin env over one horizon)
    nthread = min(n, os.cpu_count() or 1)      # the env's default (FetchObstacleEnv nthread=None)
    twin = make_env(task, n, seed=0)
    td = twin.reset()
    obs_mocap, horizon = twin._obs_mocap, twin.horizon
    path = []
    for i in range(horizon):
        td = twin.step(td.set("action", actions[i % 64]))["next"]
        path.append(twin._mocap_pos[:, obs_mocap].copy())
    twin.close()
    base = mujoco.batch.Batch(model, nsim=n, nthread=nthread, persistent=True)
    b_qpos, b_qvel, b_mpos, b_mquat = (base.bind(k) for k in ("qpos", "qvel", "mocap_pos", "mocap_quat"))
    b_warm, b_xpos, b_xquat = base.bind("qacc_warmstart"), base.bind("xpos"), base.bind("xquat")
    for name, arr in (("qpos", b_qpos), ("qvel", b_qvel), ("mocap_pos", b_mpos), ("mocap_quat", b_mquat)):
        arr[:] = np.stack([getattr(d, name) for d in datas])
    base.forward()
    gbody, rm = env.ids.gripper_body, env.ids.robot_mocap
    fingers = list(env.ids.finger_qpos)
    bstate = {"k": 0}

    def batch_step():
        for _ in range(steps):
            i = bstate["k"] = (bstate["k"] + 1) % 64
            a = np.clip(actions[i].numpy().astype(np.float64), -1.0, 1.0)
            b_mpos[:, obs_mocap] = path[bstate["k"] % horizon]
            b_mpos[:, rm] = b_xpos[:, gbody] + ACTION_SCALE * a[:, :3]
            b_mquat[:, rm] = quat_normalize(b_xquat[:, gbody] + _QUAT_DELTA)
            base.step(nstep=nsub, stage=mujoco.mjtStage.mjSTAGE_ACC)
            b_qpos[:, fingers] = 0.0

    t = interleaved({"env": make_step(env, "env"), "pixels": make_step(penv, "pixels"), "raw": raw,
                     "raw_batch": raw_batch, "batch_step": batch_step}, repeat=1, rounds=rounds)
    env.close()
    penv.close()
    sps = {k: n * steps / v for k, v in t.items()}
    return {
        "env_sps": sps["env"], "pixels_sps": sps["pixels"], "raw_sps": sps["raw"],
        "raw_batch_sps": sps["raw_batch"], "batch_step_sps": sps["batch_step"], "nthread": nthread,
        "env_vs_batch_step": sps["env"] / sps["batch_step"],
        "env_vs_raw": sps["env"] / sps["raw"],
        "env_vs_raw_batch": sps["env"] / sps["raw_batch"],
        "pixel_ms_per_frame": 1000 * (t["pixels"] - t["env"]) / (n * steps),
    }


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("--quick", action="store_true", help="fewer steps and rounds (smoke run)")
    p.add_argument("--tasks", nargs="*", default=task_names())
    p.add_argument("--sizes", nargs="*", type=int, default=[1, 8, 32, 50], help="n_envs (32 and 50 are the headline)")
    args = p.parse_args()
    torch.set_num_threads(1)
    rounds = 3 if args.quick else 7
    results = {}
    print(f"{'task':22s} {'n':>3s} {'env st/s':>9s} {'pix st/s':>9s} {'raw st/s':>9s} {'batch st/s':>10s} "
          f"{'env/raw':>8s} {'env/batch':>9s} {'env/Batch.step':>14s} {'ms/frame':>8s}")
    for task in args.tasks:
        for n in args.sizes:
            # blocks of at least 8 batched steps (about 0.1 s at n = 32): shorter ones are mostly timer and
            # scheduler noise on a shared host, and the headline is the worst of ten ratios
            steps = max(4, 40 // n) if args.quick else max(8, 320 // n)
            r = bench(task, n, steps, rounds)
            results[f"{task}/n{n}"] = {k: round(v, 4) for k, v in r.items()}
            print(f"{task:22s} {n:3d} {r['env_sps']:9.1f} {r['pixels_sps']:9.1f} {r['raw_sps']:9.1f} "
                  f"{r['raw_batch_sps']:10.1f} {r['env_vs_raw']:8.3f} {r['env_vs_raw_batch']:9.3f} "
                  f"{r['env_vs_batch_step']:14.3f} "
                  f"{r['pixel_ms_per_frame']:8.3f}", flush=True)
    ref_n = 32 if 32 in args.sizes else max(args.sizes)      # e.g. a smoke run at other sizes
    at_ref = {t: results[f"{t}/n{ref_n}"] for t in args.tasks}
    worst = min(at_ref, key=lambda t: at_ref[t]["env_vs_raw"])
    sizes = [n for n in (32, 50) if n in args.sizes] or [ref_n]
    head = {(t, n): results[f"{t}/n{n}"]["env_vs_batch_step"] for t in args.tasks for n in sizes}
    worst_b = min(head, key=head.get)
    emit({
        "benchmark": "env_throughput",
        "env_vs_batch_step": head[worst_b],
        "env_vs_batch_step_task": f"{worst_b[0]}/n{worst_b[1]}",
        "env_vs_batch_step_per_task": {f"{t}/n{n}": v for (t, n), v in head.items()},
        "env_vs_raw_mujoco": at_ref[worst]["env_vs_raw"],
        "env_vs_raw_mujoco_task": worst,
        "pixel_ms_per_frame_max_n32": max(v["pixel_ms_per_frame"] for v in at_ref.values()),   # at ref_n
        "results": results,
        "machine": machine(),
    })


if __name__ == "__main__":
    main()
