"""Does TorchRL's RayCollector fit bbhgg's collection? A probe on a Ray cluster (docs/cluster.md, "RayCollector").

Builds the recipe's multi-worker collection (``collector_workers=2``: one :class:`~bbhgg.train.builder.WorkerEnvFactory`
per worker, HGG's starts and goals handed over in a file-backed :class:`~bbhgg.transforms.AssignmentTable`) but with
``torchrl.collectors.distributed.RayCollector`` in place of ``MultiSyncCollector``, and checks what the recipe needs:

1. ``total_frames=-1`` (the recipe's endless collector) yields batches;
2. a synchronous batch comes back as ``[workers, envs per worker, T]`` in worker order;
3. every episode starts at the start and chases the goal the learner wrote to the table just before the batch
   (how HGG's goals reach the workers) -- which only holds while learner and workers share one machine's files.

Usage: ``python benchmarks/ray_collector_probe.py [address=127.0.0.1:6379] [task=FetchPush] [pixels=false]``; without
an address it starts a one-machine Ray (loopback only, no dashboard, no usage statistics) and stops it at the end.
Prints one JSON line last.
"""
from __future__ import annotations

import json
import os
import secrets
import shutil
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def main(argv: list[str]) -> dict:
    args = dict(a.split("=", 1) for a in argv)
    os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
    os.environ.setdefault("MUJOCO_GL", "egl")
    import numpy as np
    import ray
    import torch
    from hydra import compose, initialize_config_dir
    from torchrl.collectors import Collector
    from torchrl.collectors.distributed import RayCollector

    from bbhgg.train import parse_config
    from bbhgg.train.builder import WorkerEnvFactory, make_agent, make_task_env
    from bbhgg.transforms import AssignmentTable

    task = args.get("task", "FetchPush")
    method = "bbox_hgg" if args.get("pixels", "false") == "true" else "hgg"
    with initialize_config_dir(str(ROOT / "recipes" / "conf"), version_base="1.3"):
        dcfg = compose("train", overrides=["experiment=small", f"task={task}", f"method={method}", "episodes=4",
                                           "hidden=32", "threads=1"])
    cfg = parse_config(dcfg)
    local = make_task_env(cfg, cfg.episodes, cfg.seed)
    base = local.base_env
    horizon = base.horizon
    agent = make_agent(cfg, local)
    workers, n_local = 2, cfg.episodes // 2

    temp_dir = None
    if "address" in args:
        ray.init(address=args["address"], include_dashboard=False, log_to_driver=False)
    else:
        os.environ.setdefault("RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER", "0")      # one machine: 127.0.0.1 only
        os.environ.setdefault("RAY_AUTH_TOKEN", secrets.token_hex(32))       # else Ray writes one to ~/.ray
        ray.init(num_cpus=workers + 1, include_dashboard=False, log_to_driver=False,
                 _temp_dir=(temp_dir := tempfile.mkdtemp(prefix="ray")), runtime_env={"env_vars": {
                     "PYTHONPATH": os.pathsep.join(filter(None, [str(ROOT), os.environ.get("PYTHONPATH")])),
                     "MUJOCO_GL": os.environ["MUJOCO_GL"]}})
    out: dict = {"task": task, "method": method, "workers": workers, "envs_per_worker": n_local,
                 "nodes": len(ray.nodes())}
    table = AssignmentTable(cfg.episodes)
    factories = [WorkerEnvFactory(cfg, n_local, cfg.seed + 1000 * (i + 1), table.path, cfg.episodes, i * n_local)
                 for i in range(workers)]
    remote = {"num_cpus": 1, "memory": 1024 ** 3}
    kw = dict(frames_per_batch=cfg.episodes * horizon, reset_at_each_iter=True, sync=True, collector_class=Collector,
              remote_configs=remote)
    try:
        # 1. the recipe's endless collector
        c = RayCollector(factories, agent.policy, total_frames=-1, **kw)
        t0 = time.perf_counter()
        out["endless_batches"] = sum(1 for _ in c)          # the recipe's `iter(collector)` with total_frames=-1
        out["endless_seconds"] = round(time.perf_counter() - t0, 3)
        c.shutdown()
        # 2.-3. a bounded one, with the table written before each batch as the recipe does
        c = RayCollector(factories, agent.policy, total_frames=10 ** 12, **kw)
        batches = iter(c)
        rng = np.random.default_rng(0)
        ok, seconds = [], []
        for k in range(3):
            xy, goals = base.sample_start_goal(cfg.episodes, rng)
            table.write(xy, goals, seed=int(rng.integers(2 ** 31)))
            t0 = time.perf_counter()
            batch = next(batches)
            seconds.append(time.perf_counter() - t0)
            out["batch_shape"] = list(batch.batch_size)
            b = batch.reshape(cfg.episodes, horizon)
            ok.append(bool(torch.allclose(b["desired_goal"][:, 0].double(), torch.as_tensor(goals), atol=1e-5)
                           and torch.allclose(b["achieved_goal"][:, 0, :2].double(), torch.as_tensor(xy), atol=1e-3)))
            c.update_policy_weights_()
        out["goals_from_table"] = all(ok)
        out["seconds_per_batch"] = round(float(np.median(seconds[1:])), 3)
        c.shutdown()
    finally:
        table.close()
        ray.shutdown()
        if temp_dir is not None:
            shutil.rmtree(temp_dir, ignore_errors=True)
    out["fits_one_machine"] = out["batch_shape"] == [workers, n_local, horizon] and out["goals_from_table"]
    # across machines the workers would open table.path on their own disks: the learner's writes never reach them
    out["fits_across_machines"] = False
    return out


if __name__ == "__main__":
    print(json.dumps(main(sys.argv[1:])))
