"""Tests of the gymnasium goal-env adapter (the SB3 peer's view of our FetchPush)."""
from __future__ import annotations

import warnings

import numpy as np
import pytest
import torch
from tensordict import TensorDict

gymnasium = pytest.importorskip("gymnasium")

from gymnasium.utils.env_checker import check_env  # noqa: E402

from bbhgg.envs import make_env  # noqa: E402
from bbhgg.envs.gym_adapter import GoalEnvAdapter  # noqa: E402

KEYS = ("observation", "achieved_goal", "desired_goal")


@pytest.fixture(scope="module")
def adapter():
    env = GoalEnvAdapter("FetchPush", seed=0)
    yield env
    env.close()


def rollout(env, seed, actions):
    obs, _ = env.reset(seed=seed)
    out = [obs]
    for a in actions:
        obs, *_ = env.step(a)
        out.append(obs)
    return {k: np.stack([o[k] for o in out]) for k in KEYS}


def test_check_env_passes(adapter):
    # The only warnings expected: unbounded observation boxes (as gymnasium-robotics' Fetch envs have) and no
    # render modes to test (the adapter does not render: there is no spec to make it from).
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(adapter, skip_render_check=True)
    unexpected = [str(w.message) for w in caught if "infinity" not in str(w.message)]
    assert not unexpected, unexpected


def test_sb3_check_env_passes(adapter):
    # SB3's own checker also calls compute_reward on a batch of goals, as HerReplayBuffer does
    pytest.importorskip("stable_baselines3")
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        sb3_check_env(adapter, warn=True)
    assert not caught, [str(w.message) for w in caught]


def test_spaces_and_types(adapter):
    obs, info = adapter.reset(seed=3)
    assert set(obs) == set(KEYS)
    assert obs["observation"].shape == (25,) and obs["achieved_goal"].shape == obs["desired_goal"].shape == (3,)
    assert all(v.dtype == np.float32 for v in obs.values())
    assert adapter.action_space == gymnasium.spaces.Box(-1.0, 1.0, (4,), np.float32)
    assert isinstance(info["is_success"], bool)
    obs, reward, terminated, truncated, info = adapter.step(np.zeros(4, np.float32))
    assert obs in adapter.observation_space
    assert type(reward) is float and terminated is False and type(truncated) is bool
    assert isinstance(info["is_success"], bool)


def test_truncation_at_horizon(adapter):
    assert adapter.horizon == 50
    rng = np.random.default_rng(0)
    for _ in range(2):  # the second episode checks that reset restarts the step count
        adapter.reset()
        flags = [adapter.step(rng.uniform(-1, 1, 4))[2:4] for _ in range(adapter.horizon)]
        assert not any(term for term, _ in flags)
        assert [trunc for _, trunc in flags] == [False] * (adapter.horizon - 1) + [True]


def test_compute_reward_matches_env_reward(adapter):
    obs, _ = adapter.reset(seed=5)
    # goal at the puck, then the gripper drives into the puck and pushes it away: the first steps succeed
    # (reward 0), the later ones fail (-1), so both cases occur
    # the goal at the puck, through the goal protocol: one resting step of the inner env with that desired_goal
    # (the adapter's steps carry no goal, so the env keeps it)
    td = adapter.env.step(TensorDict({"action": torch.zeros(1, 4), "desired_goal": torch.as_tensor(obs["achieved_goal"])[None]},
                                     batch_size=[1]))["next"]
    obs = {k: td[k][0].numpy() for k in ("observation", "achieved_goal", "desired_goal")}
    ag, dg, rewards, success = [], [], [], []
    for _ in range(adapter.horizon):
        grip, puck = obs["observation"][0:3], obs["observation"][3:6]
        action = np.zeros(4, np.float32)
        action[:2] = np.clip(20 * (puck[:2] - grip[:2]), -1, 1)
        obs, r, _, _, info = adapter.step(action)
        ag.append(obs["achieved_goal"]), dg.append(obs["desired_goal"]), rewards.append(r)
        success.append(info["is_success"])
    ag, dg, rewards = np.stack(ag), np.stack(dg), np.array(rewards, np.float32)
    assert set(rewards.tolist()) == {0.0, -1.0}
    batch = adapter.compute_reward(ag, dg, [{}] * len(ag))  # vectorised, as HerReplayBuffer calls it
    assert batch.shape == (adapter.horizon,) and batch.dtype == np.float32
    np.testing.assert_array_equal(batch, rewards)
    np.testing.assert_array_equal(batch == 0, np.array(success))
    single = [float(adapter.compute_reward(a, d, {})) for a, d in zip(ag, dg)]
    np.testing.assert_array_equal(single, rewards)
    # relabelled goals: at the threshold the goal is missed, inside it reached (success is d < threshold)
    thr = adapter.distance_threshold
    off = np.array([[0.0, 0.0, 0.0], [thr * 0.99, 0.0, 0.0], [0.0, thr * 1.01, 0.0], [0.0, 0.0, 2 * thr]])
    np.testing.assert_array_equal(adapter.compute_reward(ag[:4], ag[:4] + off, None), [0.0, 0.0, -1.0, -1.0])


def test_seeding_reproducible(adapter):
    actions = np.random.default_rng(2).uniform(-1, 1, (10, 4)).astype(np.float32)
    a = rollout(adapter, 7, actions)
    b = rollout(adapter, 7, actions)
    c = rollout(adapter, 8, actions)
    for k in KEYS:
        np.testing.assert_array_equal(a[k], b[k])
    assert not np.array_equal(a["desired_goal"], c["desired_goal"])
    # reset(seed=s) replays the episodes of make_env(task, 1, seed=s)
    ref = make_env("FetchPush", 1, seed=7).reset()
    for k in KEYS:
        np.testing.assert_array_equal(a[k][0], ref[k][0].numpy())
    # an unseeded reset continues the stream: consecutive episodes differ
    first = adapter.reset(seed=9)[0]["desired_goal"]
    assert not np.array_equal(first, adapter.reset()[0]["desired_goal"])


def test_refuses_batched_env():
    with pytest.raises(ValueError, match="n_envs"):
        GoalEnvAdapter(make_env("FetchPush", 2, seed=0))


def test_sb3_her_ddpg_runs(adapter):
    # A few hundred steps of the peer's learner: HerReplayBuffer relabels through compute_reward.
    sb3 = pytest.importorskip("stable_baselines3")
    from stable_baselines3.common.noise import NormalActionNoise

    torch.manual_seed(0)
    model = sb3.DDPG("MultiInputPolicy", adapter, replay_buffer_class=sb3.HerReplayBuffer,
                     replay_buffer_kwargs=dict(n_sampled_goal=4, goal_selection_strategy="future"),
                     buffer_size=1000, learning_starts=100, batch_size=32, policy_kwargs=dict(net_arch=[16]),
                     action_noise=NormalActionNoise(np.zeros(4), 0.2 * np.ones(4)), seed=0, device="cpu")
    model.learn(150)
    buf = model.replay_buffer
    assert model.num_timesteps == 150 and model._n_updates > 0
    assert buf.size() == 150 and set(np.unique(buf.rewards[:150]).tolist()) <= {0.0, -1.0}
    samples = buf.sample(64)
    assert samples.rewards.shape == (64, 1)
    assert set(np.unique(samples.rewards.numpy()).tolist()) <= {0.0, -1.0}
