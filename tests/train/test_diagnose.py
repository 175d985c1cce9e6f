"""recipes/diagnose.py: stretches from the logs, what HER and the energy sampler feed (on a filled buffer and one read
back from its dump without unpickling), how the networks move; and the whole recipe on a tiny training run."""
from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch
from tensordict import TensorDict

from bbhgg.replay import HindsightReplayBuffer, goal_reward

ROOT = Path(__file__).resolve().parents[2]


def episodes(n, T, moved):
    """n episodes of T steps; those with moved[i] push the puck 0.3 m along x over the episode, the others not."""
    start = torch.rand(n, 1, 3)
    step = torch.tensor(moved, dtype=torch.float32)[:, None, None] * torch.tensor([0.3 / T, 0.0, 0.0])
    ag = start + step * torch.arange(T + 1)[None, :, None]
    done = torch.arange(T).eq(T - 1).expand(n, T)[..., None]
    return TensorDict({"observation": torch.randn(n, T, 4), "desired_goal": torch.ones(n, T, 3),
                       "achieved_goal": ag[:, :-1], "action": torch.zeros(n, T, 4),
                       "next": {"observation": torch.randn(n, T, 4), "desired_goal": torch.ones(n, T, 3),
                                "achieved_goal": ag[:, 1:], "reward": -torch.ones(n, T, 1), "done": done,
                                "terminated": torch.zeros(n, T, 1, dtype=torch.bool)}}, [n, T])


def test_replay_feed_counts_untouched_and_newest_episodes(recipe):
    diag = recipe("diagnose")
    T = 10
    rb = HindsightReplayBuffer(goal_reward(), horizon=T, capacity_episodes=8, energy=True, batch_size=400)
    rb.extend_episodes(episodes(4, T, [True, True, False, False]))
    rb.extend_episodes(episodes(4, T, [False, False, False, False]))   # the newest 4: a parked policy's
    out = diag.replay_feed(rb, batches=5, newest=4)
    assert out["untouched_buffer"] == pytest.approx(6 / 8) and out["newest_buffer"] == 0.5
    assert out["untouched_rows"] < 0.01 and out["newest_rows"] < 0.01        # the energy starves them
    assert out["her_goal_is_start"] < 0.01                                   # moved episodes' goals are not the start
    flat = HindsightReplayBuffer(goal_reward(), horizon=T, capacity_episodes=8, energy=False, batch_size=400)
    flat.extend_episodes(episodes(4, T, [True, True, False, False]))
    flat.extend_episodes(episodes(4, T, [False, False, False, False]))
    out = diag.replay_feed(flat, batches=5, newest=4)
    assert out["untouched_rows"] == pytest.approx(0.75, abs=0.05) and out["newest_rows"] == pytest.approx(0.5, abs=0.05)
    # uniform draws: 6 of 8 episodes untouched, and a relabelled goal of an untouched episode is its start
    assert out["her_goal_is_start"] == pytest.approx(0.75, abs=0.05)
    with pytest.raises(ValueError):
        diag.replay_feed(HindsightReplayBuffer(goal_reward(), horizon=T, capacity_episodes=2, batch_size=4))


def test_stretches_and_network_moves(recipe, tmp_path):
    diag = recipe("diagnose")
    run = tmp_path / "run"
    (run / "log" / "scalars" / "test").mkdir(parents=True)
    (run / "log" / "scalars" / "test" / "success.csv").write_text("2,0.2\n4,0.8\n6,0.4\n8,0.5\n10,0.9\n12,0.1\n")
    (run / "log" / "scalars" / "test" / "outcome_untouched.csv").write_text("2,0.1\n4,0.0\n6,0.6\n8,0.7\n10,0.0\n12,0.9\n")
    out = diag.log_stretches(run)
    assert out["parked"] == [[6, 8], [12, 12]] and out["collapsing"] == [[6, 8], [12, 12]]
    assert diag.log_stretches(run, drop=0.45)["collapsing"] == [[12, 12]]
    a = {"actor_network_params.w": torch.ones(4), "target_actor_network_params.w": torch.ones(4),
         "qvalue_network_params.w": torch.ones(2, 4), "target_qvalue_network_params.w": torch.zeros(2, 4)}
    b = {**a, "actor_network_params.w": torch.tensor([1.0, 1.0, 1.0, 2.0])}
    moves = diag.network_moves(a, b)
    assert moves == {"actor": pytest.approx(0.5), "target_actor": 0.0, "critic": 0.0, "target_critic": 0.0}
    assert diag.target_lag(a) == {"actor": 0.0, "critic": 1.0}


def test_read_replay_rebuilds_a_saved_buffer_without_unpickling(recipe, tmp_path, monkeypatch):
    """The buffer as the training recipe saves it (HindsightReplayBuffer.save_to), read back exactly."""
    diag = recipe("diagnose")
    from bbhgg.train.config import parse_config

    cfg = parse_config({"task": {"name": "FetchMovingObstacle"}, "method": {"name": "real"}, "buffer_episodes": 8,
                        "batch_size": 64})
    T = 10
    monkeypatch.setattr(diag, "horizon_of", lambda cfg: T)
    rb = HindsightReplayBuffer(goal_reward(), horizon=T, capacity_episodes=8, energy=True, batch_size=64)
    for _ in range(3):                                                        # 12 episodes: the storage wrapped
        rb.extend_episodes(episodes(4, T, [True, False, True, False]))
    (tmp_path / "ckpt").mkdir()
    rb.save_to(tmp_path / "ckpt" / "replay")
    import pickle
    def refuse(*args, **kw):                                                  # nothing is unpickled
        raise AssertionError("unpickled")
    monkeypatch.setattr(pickle, "load", refuse)
    monkeypatch.setattr(pickle, "loads", refuse)
    monkeypatch.setattr(torch, "load", refuse)
    back = diag.read_replay(tmp_path / "ckpt", cfg)
    assert back.n_episodes == 8 and int(back.write_count) == int(rb.write_count) == 120
    for key in ("achieved_goal", ("next", "achieved_goal"), "desired_goal"):
        assert torch.equal(back._storage._storage.get(key)[:80], rb._storage._storage.get(key)[:80])
    assert torch.equal(back.sampler.episode_energy, rb.sampler.episode_energy)
    assert diag.replay_feed(back, batches=3, newest=4) == diag.replay_feed(rb, batches=3, newest=4)
    assert diag.read_replay(tmp_path / "none", cfg) is None


def test_target_actor_swaps_the_policy_s_parameters_and_gives_them_back(recipe):
    from types import SimpleNamespace

    from bbhgg.modules import InputNormalizer, make_actor_critic
    from bbhgg.train.learner import LearnerConfig, make_learner

    diag = recipe("diagnose")
    for name in ("ddpg", "td3"):
        n = InputNormalizer(["observation"], [4])
        policy, actor, critic = make_actor_critic(n, 2, hidden=8)
        loss = make_learner(LearnerConfig(name=name), actor, critic, n).loss
        with torch.no_grad():
            loss.target_actor_network_params.apply_(lambda p: p.mul_(-1.0))
        td = TensorDict({"observation": torch.randn(5, 4)}, [5])
        live = policy(td.clone())["action"]
        agent = SimpleNamespace(loss=loss, actor=actor, policy=policy)
        with torch.no_grad(), diag.target_actor(agent):
            got = policy(td.clone())["action"]
            # what the target parameters give, applied to the actor by hand
            x = n(td.clone())[n.out_keys[0]]
            with loss.target_actor_network_params.to_module(loss.actor_network):
                want = loss.actor_network(TensorDict({n.out_keys[0]: x}, [5]))["action"]
        assert torch.allclose(got, want) and not torch.allclose(got, live)
        assert torch.equal(policy(td.clone())["action"], live)          # the live actor is back
        assert all(torch.equal(a, b) for a, b in zip(actor.parameters(), loss.actor_network_params.values(True, True)))


@pytest.mark.slow
def test_diagnose_on_a_tiny_training_run(tmp_path):
    env = {**os.environ, "PYTHONPATH": str(ROOT), "MUJOCO_GL": "egl", "LP_NUM_THREADS": "0"}
    run_dir = tmp_path / "run"
    subprocess.run([sys.executable, "recipes/train.py", "experiment=small", "task=FetchMovingObstacle", "method=real",
                    "episodes=4", "updates_per_episode=2", "warmup_steps=100", "eval_episodes=4", "batch_size=32",
                    "buffer_episodes=40", "hidden=32", "threads=1", "cycles=3", f"run_dir={run_dir}"],
                   cwd=ROOT, env=env, check=True, capture_output=True, timeout=900)
    res = subprocess.run([sys.executable, "recipes/diagnose.py", f"run_dir={run_dir}", "episodes=4", "batches=3",
                          "target_test=true"],
                         cwd=ROOT, env=env, check=True, capture_output=True, text=True, timeout=900)
    out = json.loads(res.stdout.strip().splitlines()[-1])
    assert out["task"] == "FetchMovingObstacle" and out["logs"]["tests"] == 3
    tags = list(out["checkpoints"])
    assert tags[-1] == "latest-000003" and len(tags) >= 2
    last = out["checkpoints"]["latest-000003"]
    assert last["cycle"] == 3 and last["critic"]["all"]["episodes"] == 4
    assert 0.0 <= last["replay"]["untouched_rows"] <= 1.0 and last["replay"]["episodes"] == 12
    assert last["moved_since"]["actor"] > 0 and set(last["target_lag"]) == {"actor", "critic"}
    assert "| checkpoint (cycle) | group |" in res.stdout
    pol = last["policies"]
    assert set(pol) == {"live", "target"} and all(0.0 <= pol[w]["success_N0"] <= pol[w]["success"] <= 1.0 for w in pol)
    assert "| checkpoint | live actor: success, N0 / N2 / N4 | target actor" in res.stdout
