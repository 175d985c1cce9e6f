"""Env steps per second of parallel collection: TorchRL's MultiSyncCollector with 1 and 2 worker processes, beside
the single-process batched env, in one run.

All three collect whole episodes of the same total number of envs (``--n-envs``, the paper's 50 episodes per
cycle by default) with the paper's policy (normaliser + 3 x 256 actor, state extension inputs) plus the training
exploration noise, as ``recipes/train.py`` does:

* ``single``: ``env.rollout`` on one batched env in this process (MuJoCo's batch on all cores' threads);
* ``workers_1`` / ``workers_2``: ``MultiSyncCollector`` over 1 or 2 worker processes, each with ``n / k`` envs and
  one MuJoCo thread, started once (start-up excluded), HGG-style assignments written before every batch
  (:class:`bbhgg.transforms.AssignmentTable`), as the recipe's ``collector_workers=k`` does.

``two_workers_speedup`` = workers_2 / workers_1 env steps per second (target >= 1.6 on 2 cores);
``two_workers_vs_single`` = workers_2 / single. Batches are timed round-robin (median of ``--rounds``).

    MUJOCO_GL=egl LP_NUM_THREADS=0 python benchmarks/collection_scaling.py [--task FetchMovingObstacle] [--quick]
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


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("--task", default="FetchMovingObstacle")
    p.add_argument("--method", default="real")
    p.add_argument("--n-envs", type=int, default=50)
    p.add_argument("--rounds", type=int, default=5)
    p.add_argument("--quick", action="store_true", help="2 rounds (smoke run)")
    args = p.parse_args()
    rounds = 2 if args.quick else args.rounds
    torch.set_num_threads(1)
    method = {"real": {"name": "real", "hgg": True, "state_extension": True, "eta": -3.0}}.get(args.method,
                                                                                               {"name": args.method})
    cfg = parse_config({"task": {"name": args.task}, "method": method, "episodes": args.n_envs})
    env = make_task_env(cfg, args.n_envs, seed=0)
    base = env.base_env
    T, n = base.horizon, args.n_envs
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

    def run_single():
        with torch.no_grad():
            env.rollout(T, explore, auto_reset=True, break_when_any_done=False)

    def run_workers(k):
        def run():
            xy, goal = base.sample_start_goal(n, rng)
            tables[k].write(xy, goal)
            next(iters[k])
        return run

    variants = {"single": run_single, "workers_1": run_workers(1), "workers_2": run_workers(2)}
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
    for c in collectors.values():
        c.shutdown()
    for t in tables.values():
        t.close()
    env.close()
    sps = {k: n * T / statistics.median(v) for k, v in samples.items()}
    for k, v in sps.items():
        print(f"{k:10s} {v:8.0f} env steps/s  ({statistics.median(samples[k]):.2f} s per batch of {n} x {T})")
    emit({"benchmark": "collection_scaling", "task": args.task, "n_envs": n, "rounds": rounds,
          "env_steps_per_s": sps, "two_workers_speedup": sps["workers_2"] / sps["workers_1"],
          "two_workers_vs_single": sps["workers_2"] / sps["single"], "machine": machine(),
          "cpu_count": os.cpu_count()})


if __name__ == "__main__":
    main()
