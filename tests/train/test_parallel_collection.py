"""Multi-process collection: HGG's starts and goals reach every worker's envs, and the recipe trains with 2 workers."""
from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch
from tensordict.nn import TensorDictSequential
from torchrl.collectors import MultiSyncCollector
from torchrl.modules import AdditiveGaussianModule

from bbhgg.modules import InputNormalizer, make_actor_critic
from bbhgg.train.builder import WorkerEnvFactory
from bbhgg.train.config import parse_config
from bbhgg.transforms import AssignmentTable

ROOT = Path(__file__).resolve().parents[2]


@pytest.mark.slow
def test_assignments_reach_every_worker():
    cfg = parse_config({"task": {"name": "FetchMovingObstacle"}, "method": {"name": "real", "hgg": True,
                                                                             "state_extension": True, "eta": -3.0}})
    n, workers = 3, 2
    table = AssignmentTable(n * workers)
    factories = [WorkerEnvFactory(cfg, n, 100 + i, table.path, n * workers, i * n) for i in range(workers)]
    probe = factories[0]()
    norm = InputNormalizer(["observation", "desired_goal", "obstacle_features"], [25, 3, 11])
    policy, _, _ = make_actor_critic(norm, 4, hidden=16)
    explore = TensorDictSequential(policy, AdditiveGaussianModule(probe.action_spec_unbatched, sigma_init=0.2,
                                                                  sigma_end=0.2))
    T = probe.base_env.horizon
    probe.close()
    collector = MultiSyncCollector(factories, explore, frames_per_batch=n * workers * T, total_frames=-1,
                                   reset_at_each_iter=True, cat_results="stack")
    try:
        batches = iter(collector)
        for k in range(2):                           # two batches, two different tables
            g = torch.Generator().manual_seed(k)
            starts = torch.tensor([1.30, 0.93]) + (torch.rand(n * workers, 2, generator=g) - 0.5) * 0.04
            goals = torch.cat([torch.tensor([1.30, 0.57]) + (torch.rand(n * workers, 2, generator=g) - 0.5) * 0.2,
                               torch.full((n * workers, 1), 0.42)], -1)
            table.write(starts, goals)
            batch = next(batches).reshape(n * workers, T)
            torch.testing.assert_close(batch["achieved_goal"][:, 0, :2], starts, atol=1e-4, rtol=0)
            torch.testing.assert_close(batch["desired_goal"][:, 0], goals, atol=1e-6, rtol=0)
            torch.testing.assert_close(batch["next", "desired_goal"][:, -1], goals, atol=1e-6, rtol=0)
            # the transforms after the assignment saw the placed puck: the state extension's features at t = 0
            assert (batch["obstacle_features"][:, 0, 2:4] == 0).all()   # no velocity at the first observation
            assert bool(batch["next", "done"][:, -1].all()) and not bool(batch["next", "done"][:, :-1].any())
    finally:
        collector.shutdown()
        table.close()


@pytest.mark.slow
def test_recipe_trains_with_two_collector_workers(tmp_path):
    run = tmp_path / "run"
    env = {**os.environ, "MUJOCO_GL": "egl", "PYTHONUNBUFFERED": "1"}
    cmd = [sys.executable, str(ROOT / "recipes" / "train.py"), "experiment=small", "task=FetchPush", "method=hgg",
           "cycles=2", "episodes=4", "updates_per_episode=2", "warmup_steps=100", "eval_episodes=4", "batch_size=32",
           "buffer_episodes=20", "hidden=32", "threads=1", "collector_workers=2", f"run_dir={run}"]
    p = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=600)
    assert p.returncode == 0, p.stdout[-3000:] + p.stderr[-3000:]
    result = json.loads((run / "result.json").read_text())
    assert result["cycle"] == 2 and result["env_steps"] == 2 * 4 * 50 and result["updates"] > 0
    p = subprocess.run(cmd[:-1] + [f"run_dir={tmp_path / 'bad'}", "episodes=5"], capture_output=True, text=True,
                       env=env, timeout=300)
    assert p.returncode != 0 and "split evenly" in (p.stdout + p.stderr)
