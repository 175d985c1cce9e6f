"""Env steps per second of parallel collection: TorchRL's MultiSyncCollector with 1 and 2 worker processes, beside
the default in-process batched env, with and without pixels, in one run.

All variants collect whole episodes of the same total number of envs (``--n-envs``, the paper's 50 episodes per
cycle by default) for the task's horizon, with the paper's policy (normaliser + 3 x 256 actor, state extension
inputs) plus the training exploration noise, as ``recipes/train.py`` does:

* ``inprocess``: ``env.rollout`` on one batched env in this process, built as the recipe builds it with
  ``collector_workers=1`` (``make_task_env`` with MuJoCo's default thread count);
* ``workers_1`` / ``workers_2``: ``MultiSyncCollector`` over 1 or 2 worker processes
  (:class:`bbhgg.train.builder.WorkerEnvFactory`: ``n / k`` envs and one MuJoCo thread each), started once
  (start-up excluded), HGG-style assignments written before every batch (:class:`bbhgg.transforms.AssignmentTable`),
  as the recipe's ``collector_workers=k`` does.

Modes (``--modes``): ``state`` (the Real method: simulator boxes, no rendering) and ``pixels`` (Bbox-HGG: every
step renders the top view and runs the shipped BboxEncoder, ``boxes=encoder``). Within a mode the three variants
are timed round-robin, one batch each per round, and the median of ``--rounds`` batches is taken.

``workers_vs_inprocess`` = ``{mode: {"workers_1": ..., "workers_2": ...}}``, workers / in-process env steps per
second (the headline: what a user gains with ``collector_workers``); ``two_workers_speedup`` = ``{mode:
workers_2 / workers_1}``. The host's 1-minute load average before and after each mode is recorded.

    MUJOCO_GL=egl LP_NUM_THREADS=0 python benchmarks/collection_scaling.py [--task FetchMovingObstacle] \
        [--modes state pixels] [--n-envs 50] [--rounds 5] [--quick]
"""
from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("LP_NUM_THREADS", "0")
sys.path.insert(0, str(Path(__file__).parent))

import numpy as np  # noqa: E402
import torch  # noqa: E402
from _common import emit, machine  # noqa: E402
from tensordict.nn import TensorDictSequential  # noqa: E402
from torchrl.collectors import MultiSyncCollector  # noqa: E402
from torchrl.modules import AdditiveGaussianModule, EGreedyModule  # noqa: E402

from bbhgg.train.builder import WorkerEnvFactory, make_agent, make_task_env  # noqa: E402
from bbhgg.train.config import parse_config  # noqa: E402
from bbhgg.transforms import AssignmentTable  # noqa: E402


METHODS = {"state": {"name": "real", "hgg": True, "state_extension": True, "eta": -3.0},
           "pixels": {"name": "bbox_hgg", "hgg": True, "state_extension": True, "eta": -5.0, "boxes": "encoder"}}


def measure(task: str, mode: str, n: int, rounds: int) -> dict:
    """Seconds per batch of ``n`` episodes for the in-process env and 1 and 2 workers, round-robin."""
    cfg = parse_config({"task": {"name": task}, "method": METHODS[mode], "episodes": n})
    env = make_task_env(cfg, n, seed=0)
    base = env.base_env
    T = base.horizon
    agent = make_agent(cfg, env)
    spec = env.action_spec_unbatched
    explore = TensorDictSequential(agent.policy, AdditiveGaussianModule(spec, sigma_init=0.2, sigma_end=0.2),
                                   EGreedyModule(spec, eps_init=0.3, eps_end=0.3))
    rng = np.random.default_rng(0)

    collectors, tables, iters = {}, {}, {}
    for k in (1, 2):
        tables[k] = AssignmentTable(n)
        factories = [WorkerEnvFactory(cfg, n // k, 100 + i, tables[k].path, n, i * (n // k)) for i in range(k)]
        collectors[k] = MultiSyncCollector(factories, explore, frames_per_batch=n * T, total_frames=-1,
                                           reset_at_each_iter=True, cat_results="stack")
        iters[k] = iter(collectors[k])

    def run_inprocess():
        with torch.no_grad():
            env.rollout(T, explore, auto_reset=True, break_when_any_done=False)

    def run_workers(k):
        def run():
            xy, goal = base.sample_start_goal(n, rng)
            tables[k].write(xy, goal)
            next(iters[k])
        return run

    variants = {"inprocess": run_inprocess, "workers_1": run_workers(1), "workers_2": run_workers(2)}
    load0 = os.getloadavg()[0]
    try:
        for fn in variants.values():      # warm-up: first batches (worker start-up, first renders, caches)
            fn()
        samples = {k: [] for k in variants}
        names = list(variants)
        for r in range(rounds):
            order = names[r % len(names):] + names[:r % len(names)]
            for k in order:
                t0 = time.perf_counter()
                variants[k]()
                samples[k].append(time.perf_counter() - t0)
    finally:
        for c in collectors.values():
            c.shutdown()
        for t in tables.values():
            t.close()
        env.close()
    sps = {k: n * T / statistics.median(v) for k, v in samples.items()}
    for k, v in sps.items():
        print(f"{mode:6s} {k:10s} {v:8.0f} env steps/s  ({statistics.median(samples[k]):.2f} s per batch of "
              f"{n} x {T})", flush=True)
    return {"env_steps_per_s": sps, "horizon": T, "loadavg_1min": [round(load0, 2), round(os.getloadavg()[0], 2)]}


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("--task", default="FetchMovingObstacle")
    p.add_argument("--modes", nargs="+", default=["state", "pixels"], choices=list(METHODS))
    p.add_argument("--n-envs", type=int, default=50)
    p.add_argument("--rounds", type=int, default=5)
    p.add_argument("--quick", action="store_true", help="2 rounds (smoke run)")
    args = p.parse_args()
    rounds = 2 if args.quick else args.rounds
    if args.n_envs % 2:
        raise SystemExit("--n-envs must be even (two workers share the envs)")
    torch.set_num_threads(1)
    res = {mode: measure(args.task, mode, args.n_envs, rounds) for mode in args.modes}
    sps = {m: r["env_steps_per_s"] for m, r in res.items()}
    emit({"benchmark": "collection_scaling", "task": args.task, "n_envs": args.n_envs, "rounds": rounds,
          "env_steps_per_s": sps,
          "workers_vs_inprocess": {m: {k: v[k] / v["inprocess"] for k in ("workers_1", "workers_2")}
                                   for m, v in sps.items()},
          "two_workers_speedup": {m: v["workers_2"] / v["workers_1"] for m, v in sps.items()},
          "loadavg_1min": {m: r["loadavg_1min"] for m, r in res.items()}, "machine": machine(),
          "cpu_count": os.cpu_count()})


if __name__ == "__main__":
    main()
