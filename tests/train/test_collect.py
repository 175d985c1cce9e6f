"""bbhgg.train.collect: one collector interface over the in-process env and MultiSyncCollector workers."""
import json

import numpy as np
import pytest
import torch
from torchrl.envs.utils import RandomPolicy

from bbhgg.hgg import HGGSampler, TrajectoryPool
from bbhgg.train.builder import make_task_env
from bbhgg.train.collect import (Generator, LocalCollector, WorkerCollector, hgg_goal_metrics, hgg_value_weight,
                                 make_collector)
from bbhgg.train.config import parse_config
from bbhgg.transforms import HGGGoalTransform


def _cfg(**kw):
    return parse_config({"task": {"name": "FetchPush"}, "method": {"name": "her"}, "hidden": 16, "episodes": 2, **kw})


def test_generator_round_trip():
    g = Generator(np.random.default_rng(3))
    state = json.loads(json.dumps(g.rng_state()))
    a = g.rng.random(4)
    g.set_rng_state(state)
    assert np.array_equal(g.rng.random(4), a)


def test_local_collector_batch_and_generators():
    cfg = _cfg()
    env = make_task_env(cfg, 2, 0)
    c = make_collector(cfg, env, RandomPolicy(env.action_spec), RandomPolicy(env.action_spec), None)
    assert isinstance(c, LocalCollector)
    horizon = env.base_env.horizon
    state = json.loads(json.dumps(c.state_dict()))       # JSON-serialisable
    torch.manual_seed(0)
    a = c.collect(warm=True)
    assert a.batch_size == (2, horizon)
    assert a["next", "done"][:, -1].all() and not a["next", "done"][:, :-1].any()
    c.load_state_dict(state)                             # the same starts and goals again
    torch.manual_seed(0)
    b = c.collect(warm=True)
    assert torch.equal(a["desired_goal"], b["desired_goal"]) and torch.equal(a["action"], b["action"])
    c.update_policy_weights()
    c.shutdown()


def test_local_collector_explores_unless_warm():
    cfg = _cfg()
    env = make_task_env(cfg, 2, 0)
    calls = []

    class Zero(RandomPolicy):
        def __call__(self, td):
            calls.append(1)
            td["action"] = torch.zeros(td.shape + env.action_spec_unbatched.shape)
            return td

    c = LocalCollector(env, Zero(env.action_spec), RandomPolicy(env.action_spec), env.base_env.horizon)
    batch = c.collect(warm=False)
    assert calls and (batch["action"] == 0).all()
    calls.clear()
    assert (c.collect(warm=True)["action"] != 0).any() and not calls


def test_worker_collector_state_without_starting_workers():
    cfg = _cfg(collector_workers=2, seed=5)
    env = make_task_env(cfg, 2, 0)
    hgg = HGGGoalTransform(HGGSampler(TrajectoryPool(4), lambda td: torch.zeros(td.shape)), enabled=False)
    c = make_collector(cfg, env, RandomPolicy(env.action_spec), RandomPolicy(env.action_spec), hgg)
    try:
        assert isinstance(c, WorkerCollector) and len(c.factories) == 2
        state = json.loads(json.dumps(c.state_dict()))
        a = c.targets.rng.random(3)
        c.load_state_dict({**state, "frames": 700})
        assert np.array_equal(c.targets.rng.random(3), a) and c.frames == 700
        c.update_policy_weights()                       # no workers yet: nothing to send
        fresh = WorkerCollector(cfg, env.base_env, None, hgg, env.base_env.horizon)   # seeded [seed, 7]
        assert json.dumps(fresh.targets.rng_state()) == state["targets"]
        fresh.shutdown()
    finally:
        c.shutdown()


def test_hgg_value_weight_is_the_authors_max_dis_scaling():
    cfg = _cfg()
    env = make_task_env(cfg, 2, 0)
    sampler = HGGSampler(TrajectoryPool(4), lambda td: torch.zeros(td.shape))
    sampler.distance = lambda a, b: (a - b).norm(dim=-1)
    state = env.base_env.rng_state()
    w = hgg_value_weight(sampler, env.base_env, 500, gamma=0.98, lipschitz=5.0)   # 2 resets of 2 pairs
    env.base_env.set_rng_state(state)
    pairs = [env.base_env.reset() for _ in range(2)]
    d = torch.cat([(p["achieved_goal"].double() - p["desired_goal"].double()).norm(dim=-1) for p in pairs])
    assert w == pytest.approx(HGGSampler.default_value_weight(float(d.max()), gamma=0.98, lipschitz=5.0))


def test_hgg_goal_metrics_without_goals():
    from types import SimpleNamespace
    assert hgg_goal_metrics(SimpleNamespace(last_goals=None, last_targets=None)) == {"train/hgg_goal_to_target": 0.0}
