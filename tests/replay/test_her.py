"""HER replay: relabelling within episodes from ag_{t+1..T}, rewards from the callable, wrap-around, energy."""
from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict
from torchrl.data import HERReplayBuffer, LazyTensorStorage, ReplayBuffer

from bbhgg.replay import EnergySampler, HindsightReplayBuffer, goal_reward, trajectory_energy

T = 10


def episodes(n: int, first_id: int = 0, moving: torch.Tensor | None = None) -> TensorDict:
    """[n, T] episodes whose achieved goal encodes (episode id, step): ag_t = (id, t, 0) (unless not moving)."""
    ids = torch.arange(first_id, first_id + n, dtype=torch.float32)[:, None].expand(n, T)
    t = torch.arange(T, dtype=torch.float32)[None].expand(n, T)
    ag = torch.stack([ids, t, torch.zeros_like(t)], -1)
    ag_next = torch.stack([ids, t + 1, torch.zeros_like(t)], -1)
    if moving is not None:
        ag[~moving] = ag[~moving][:, :1]
        ag_next[~moving] = ag[~moving][:, :1]
    done = torch.arange(T).eq(T - 1).expand(n, T)[..., None]
    goal = torch.full((n, T, 3), 100.0)
    return TensorDict({
        "observation": torch.randn(n, T, 4), "desired_goal": goal, "achieved_goal": ag,
        "action": torch.randn(n, T, 4), "episode": ids.clone(), "step": t.clone(),
        "next": {"observation": torch.randn(n, T, 4), "desired_goal": goal.clone(), "achieved_goal": ag_next,
                 "reward": -torch.ones(n, T, 1), "done": done.clone(), "truncated": done.clone(),
                 "terminated": torch.zeros(n, T, 1, dtype=torch.bool),
                 "collision": (t[..., None] == 3)},
    }, [n, T])


def test_upstream_her_crashes_after_wrap():
    """Reproduces TorchRL 0.14.1's HERReplayBuffer crash once the storage wraps (the reason for the subclass)."""
    rb = HERReplayBuffer(goal_reward(), storage=LazyTensorStorage(3 * T), batch_size=8,
                         achieved_goal_key=("next", "achieved_goal"))
    for i in range(4):
        rb.extend(episodes(1, i).reshape(-1))
        if i < 3:
            rb.sample()
    with pytest.raises(RuntimeError, match="ambiguous"):
        rb.sample()


def test_upstream_her_relabels_across_interleaved_episodes():
    """Reproduces the second upstream trap: extending a [n_envs, T] batch as time-major rows mixes episodes."""
    rb = HERReplayBuffer(goal_reward(), storage=LazyTensorStorage(4 * T), batch_size=200, her_ratio=1.0,
                         achieved_goal_key=("next", "achieved_goal"))
    rb.extend(episodes(2).transpose(0, 1).reshape(-1))   # time-major: rows alternate between the two episodes
    s = rb.sample()
    assert (s["desired_goal"][:, 0] != s["episode"]).any()


@pytest.mark.parametrize("energy", [False, True])
def test_relabel_within_episode_from_future(energy):
    rb = HindsightReplayBuffer(goal_reward(), horizon=T, capacity_episodes=6, energy=energy, batch_size=500)
    for i in range(5):  # 10 episodes into room for 6: the storage wraps twice
        rb.extend_episodes(episodes(2, 2 * i))
        s = rb.sample()
        n_her = int(0.8 * 500)
        her, rest = s[:n_her], s[n_her:]
        # relabelled goals: the achieved goal of the same episode at a step in t+1..T
        assert (her["desired_goal"][:, 0] == her["episode"]).all()
        offset = her["desired_goal"][:, 1] - her["step"]
        assert (offset >= 1).all() and (offset <= T - her["step"]).all()
        assert (her["next", "desired_goal"] == her["desired_goal"]).all()
        assert (rest["desired_goal"] == 100.0).all()
        # stored episodes are the latest 6 only
        assert set(s["episode"].unique().tolist()) <= set(range(max(0, 2 * i + 2 - 6), 2 * i + 2))
    assert rb.n_episodes == 6
    # "future" reaches the last achieved goal ag_T
    assert (offset == T - her["step"]).any()


def test_rewards_come_from_the_callable_and_keep_collisions():
    eta = -5.0

    def reward_fn(td):
        r = goal_reward(0.05)(td)
        return torch.where(td["next", "collision"], torch.full_like(r, eta), r)

    rb = HindsightReplayBuffer(reward_fn, horizon=T, capacity_episodes=4, energy=False, batch_size=400)
    rb.extend_episodes(episodes(3))
    s = rb.sample()
    her = s[:320]
    torch.testing.assert_close(her["next", "reward"], reward_fn(her))
    assert (her["next", "reward"][her["next", "collision"]] == eta).all()
    hit = (her["desired_goal"][:, 1] == her["step"] + 1) & ~her["next", "collision"][:, 0]
    assert hit.any() and (her["next", "reward"][hit] == 0).all()
    assert (s[320:]["next", "reward"] == -1).all()  # not relabelled: the stored reward


def test_whole_episodes_required():
    rb = HindsightReplayBuffer(goal_reward(), horizon=T, capacity_episodes=4, energy=False)
    bad = episodes(2)
    bad["next", "done"][0, 4] = True
    with pytest.raises(ValueError, match="whole episode"):
        rb.extend_episodes(bad)
    with pytest.raises(ValueError, match=r"\[n_episodes"):
        rb.extend_episodes(episodes(2)[:, :5])


def test_trajectory_energy_by_hand():
    ag = torch.zeros(3, 4, 3, dtype=torch.float64)
    ag[1, 2:, 0] = 0.02                     # one 2 cm step at t = 2: v = 0.5 m/s, E = 0.125, then stops
    ag[2, 1:, 2] = 0.1                      # lifted 10 cm at t = 1: potential 0.981, clipped to 0.5
    e = trajectory_energy(ag, delta_t=0.04)
    torch.testing.assert_close(e, torch.tensor([0.0, 0.125, 0.5], dtype=torch.float64))


def test_energy_sampler_prefers_energetic_episodes():
    torch.manual_seed(0)
    moving = torch.tensor([False, True, False, True])
    rb = HindsightReplayBuffer(goal_reward(), horizon=T, capacity_episodes=8, energy=True, batch_size=4000,
                               her_ratio=0.0)
    rb.extend_episodes(episodes(4, moving=moving))
    s = rb.sample()
    counts = torch.bincount(s["episode"].long(), minlength=4).double()
    assert counts[0] == 0 and counts[2] == 0
    assert counts[1] / counts[3] == pytest.approx(1.0, rel=0.15)  # equal energies, equal shares
    # within an episode the step is uniform
    steps = torch.bincount(s["step"].long(), minlength=T).double()
    assert steps.min() > 0.7 * steps.mean()


def test_energy_sampler_proportional():
    torch.manual_seed(1)
    s = EnergySampler(horizon=2, capacity_episodes=3, eps=0.0)
    s.update_priority(torch.arange(6), torch.tensor([1.0, 1.0, 2.0, 2.0, 7.0, 7.0]))
    storage = ReplayBuffer(storage=LazyTensorStorage(6))
    storage.extend(torch.zeros(6))
    idx, _ = s.sample(storage._storage, 20000)
    share = torch.bincount(idx // 2, minlength=3).double() / 20000
    torch.testing.assert_close(share, torch.tensor([0.1, 0.2, 0.7], dtype=torch.float64), atol=0.02, rtol=0)


def test_energy_sampler_uniform_mixture():
    torch.manual_seed(2)
    s = EnergySampler(horizon=2, capacity_episodes=4, eps=0.0, uniform=0.2)
    s.update_priority(torch.arange(6), torch.tensor([0.0, 0.0, 2.0, 2.0, 6.0, 6.0]))   # 3 stored, the first still
    storage = ReplayBuffer(storage=LazyTensorStorage(8))
    storage.extend(torch.zeros(6))
    idx, _ = s.sample(storage._storage, 30000)
    share = torch.bincount(idx // 2, minlength=3).double() / 30000
    expected = 0.8 * torch.tensor([0.0, 0.25, 0.75], dtype=torch.float64) + 0.2 / 3     # over the 3 stored only
    torch.testing.assert_close(share, expected, atol=0.015, rtol=0)
    with pytest.raises(ValueError, match="uniform"):
        EnergySampler(horizon=2, capacity_episodes=4, uniform=1.5)


def test_buffer_energy_uniform_draws_still_episodes():
    torch.manual_seed(3)
    moving = torch.tensor([False, True, False, True])
    rb = HindsightReplayBuffer(goal_reward(), horizon=T, capacity_episodes=8, energy=True, energy_uniform=0.4,
                               batch_size=4000, her_ratio=0.0)
    rb.extend_episodes(episodes(4, moving=moving))
    counts = torch.bincount(rb.sample()["episode"].long(), minlength=4).double() / 4000
    torch.testing.assert_close(counts, torch.tensor([0.1, 0.4, 0.1, 0.4], dtype=torch.float64), atol=0.03, rtol=0)
    with pytest.raises(ValueError, match="needs energy=True"):
        HindsightReplayBuffer(goal_reward(), horizon=T, capacity_episodes=8, energy=False, energy_uniform=0.2)


def test_energy_sampler_sampling_ratio_matches_the_draws():
    """The ratio of the episodes a buffer's last extend wrote (what train.py logs) equals their measured draw
    share over their buffer share: near 0 for still pucks (starved), and lifted by the uniform share."""
    torch.manual_seed(4)
    for uniform in (0.0, 0.3):
        rb = HindsightReplayBuffer(goal_reward(), horizon=T, capacity_episodes=8, energy=True, energy_uniform=uniform,
                                   batch_size=6000, her_ratio=0.0)
        rb.extend_episodes(episodes(4))
        rows = rb.extend_episodes(episodes(2, first_id=4, moving=torch.tensor([False, False])))   # pucks still
        newest = rows // T
        assert torch.equal(newest.unique(), torch.tensor([4, 5]))
        ratio = rb.sampler.sampling_ratio(newest, rb.n_episodes)
        assert abs(ratio - uniform) < 1e-4, (uniform, ratio)     # the still episodes hold the uniform part alone
        drawn = (rb.sample()["episode"] >= 4).double().mean().item()
        assert abs(drawn / (2 / 6) - ratio) < 0.1                # the draws agree: share / buffer share
    with pytest.raises(ValueError, match="no episodes"):
        rb.sampler.sampling_ratio(torch.tensor([], dtype=torch.long), 6)


def test_replay_save_to_and_load_from(tmp_path):
    rb = HindsightReplayBuffer(goal_reward(), horizon=T, capacity_episodes=4, energy=True)
    rb.extend_episodes(episodes(3, moving=torch.tensor([True, False, True])))
    rb.save_to(tmp_path)
    rb2 = HindsightReplayBuffer(goal_reward(), horizon=T, capacity_episodes=4, energy=True)
    rb2.load_from(tmp_path)
    assert rb2.n_episodes == 3
    torch.testing.assert_close(rb2._sampler.episode_energy, rb._sampler.episode_energy)
    assert (rb2.sample(64)["episode"] != 1).all()


def test_recompute_all_reaches_rows_that_are_not_relabelled():
    """``recompute="all"``: every row's reward comes from the callable, so changing it (eta) changes them all."""
    state = {"eta": -1.0}

    def reward_fn(td):
        r = goal_reward(0.05)(td)
        return torch.where(td["next", "collision"], torch.full_like(r, state["eta"]), r)

    for recompute in ("all", "relabelled"):
        rb = HindsightReplayBuffer(reward_fn, horizon=T, capacity_episodes=4, energy=False, batch_size=400,
                                   recompute=recompute)
        rb.extend_episodes(episodes(3))
        state["eta"] = -7.0                       # the penalty switched on after the data was stored
        s = rb.sample()
        rest = s[320:]
        if recompute == "all":
            torch.testing.assert_close(s["next", "reward"], reward_fn(s))
            assert rest["next", "collision"].any() and (rest["next", "reward"][rest["next", "collision"]] == -7.0).all()
        else:
            assert (rest["next", "reward"] == -1).all()
        state["eta"] = -1.0
    with pytest.raises(ValueError, match="recompute"):
        HindsightReplayBuffer(reward_fn, horizon=T, recompute="some")


def test_replay_energy_recipe_reads_the_newest_episodes_share(tmp_path, recipe):
    """recipes/replay_energy.py on a dumped buffer that wrapped: the newest episodes are found by the write count."""
    rb = HindsightReplayBuffer(goal_reward(), horizon=T, capacity_episodes=4, energy=True)
    rb.extend_episodes(episodes(4, moving=torch.ones(4, dtype=torch.bool)))
    rb.extend_episodes(episodes(2, first_id=4, moving=torch.zeros(2, dtype=torch.bool)))   # into slots 0, 1
    ckpt = tmp_path / "latest-000002"
    (ckpt / "replay").mkdir(parents=True)
    rb.save_to(ckpt / "replay")
    out = recipe("replay_energy").energy_shares(ckpt, newest=2)
    assert out["stored_episodes"] == 4 and out["newest"]["buffer_share"] == 0.5
    assert out["newest"]["zero_energy_share"] == 1.0 and out["older"]["zero_energy_share"] == 0.0
    assert out["newest"]["sampling_share"] < 1e-4                          # eps only
    mixed = recipe("replay_energy").energy_shares(ckpt, newest=2, uniform=0.2)
    assert mixed["newest"]["sampling_share"] == pytest.approx(0.1, abs=1e-3)   # 0.2 * 2 / 4


@pytest.mark.parametrize("energy", [False, True])
@pytest.mark.parametrize("recompute", ["relabelled", "all"])
@pytest.mark.parametrize("written", [3, 11])   # 11 episodes into 5 slots: the storage has wrapped
def test_aligned_sample_equals_the_generic_episode_search(energy, recompute, written):
    """The fast path (episodes aligned in the storage) draws the same random numbers and returns the same
    batch, bit for bit, as the parent's episode search from the done flags."""
    rb = HindsightReplayBuffer(goal_reward(), horizon=T, capacity_episodes=5, energy=energy, batch_size=64,
                               recompute=recompute)
    for first in range(0, written, 3):
        rb.extend_episodes(episodes(min(3, written - first), first_id=first,
                                    moving=torch.arange(min(3, written - first)) != 1))
    for seed in range(3):
        torch.manual_seed(seed)
        fast, info_fast = rb._sample(64)
        after_fast = torch.rand(1)
        torch.manual_seed(seed)
        slow, info_slow = rb._sample_generic(64)
        assert torch.equal(torch.rand(1), after_fast)               # the same number of draws
        assert torch.equal(info_fast["index"], info_slow["index"])
        assert set(fast.keys(True, True)) == set(slow.keys(True, True))
        for key in fast.keys(True, True):
            assert torch.equal(fast[key], slow[key]), key
    full = rb.sample()
    assert full["index"].shape == (64,) and full.batch_size == (64,)


def test_rows_written_outside_extend_episodes_use_the_generic_search():
    rb = HindsightReplayBuffer(goal_reward(), horizon=T, capacity_episodes=4, energy=False, batch_size=16)
    rb.extend_episodes(episodes(2))
    assert rb._whole_episodes
    rb.extend(episodes(1, first_id=2).reshape(-1))
    assert not rb._whole_episodes
    calls = []
    generic = rb._sample_generic
    rb._sample_generic = lambda n: calls.append(n) or generic(n)
    batch = rb.sample()
    assert calls == [16] and batch.batch_size == (16,)


def test_a_saved_buffer_keeps_its_sample_path(tmp_path):
    rb = HindsightReplayBuffer(goal_reward(), horizon=T, capacity_episodes=4, energy=False)
    rb.extend_episodes(episodes(2))
    rb.save_to(tmp_path / "a")
    rb2 = HindsightReplayBuffer(goal_reward(), horizon=T, capacity_episodes=4, energy=False)
    rb2.load_from(tmp_path / "a")
    assert rb2._whole_episodes
    torch.manual_seed(0)
    a = rb.sample(32)
    torch.manual_seed(0)
    b = rb2.sample(32)
    assert all(torch.equal(a[k], b[k]) for k in a.keys(True, True))
