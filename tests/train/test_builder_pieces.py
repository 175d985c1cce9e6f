"""The recipe's small pieces in bbhgg.train.builder and .config: the acting policy, exploration, the penalty's
holders, the stored keys, the cycle budget, the replay folders of a checkpoint."""
import torch

from bbhgg.modules import InputNormalizer, make_actor_critic
from bbhgg.train.builder import (make_acting_policy, make_exploration, make_task_env, penalty_holders, policy_keys,
                                 replay_keys, reward_fn)
from bbhgg.train.checkpoint import replay_dirs, save_checkpoint
from bbhgg.train.config import parse_config
from bbhgg.transforms import CollisionPenaltyReward


def _policy():
    policy, _, _ = make_actor_critic(InputNormalizer(["observation"], [4]), 2, hidden=8)
    return policy


def test_acting_policy_on_the_cpu_is_the_learners():
    policy = _policy()
    acting, sync = make_acting_policy(policy, torch.device("cpu"), workers=2)
    assert acting is policy
    sync()


def test_acting_policy_copy_for_workers_follows_after_sync(monkeypatch):
    policy = _policy()
    acting, sync = make_acting_policy(policy, torch.device("meta"), workers=2)   # "elsewhere": a copy on the CPU
    assert acting is not policy
    with torch.no_grad():
        for p in policy.parameters():
            p.add_(1.0)
    assert not all(torch.equal(a, b) for a, b in zip(acting.parameters(), policy.parameters()))
    sync()
    assert all(torch.equal(a, b) for a, b in zip(acting.parameters(), policy.parameters()))


def test_exploration_keeps_actions_in_bounds():
    cfg = parse_config({"task": {"name": "FetchPush"}, "method": {"name": "her"}, "hidden": 8})
    env = make_task_env(cfg, 3, 0)
    from bbhgg.train.builder import make_agent
    agent = make_agent(cfg, env)
    explore = make_exploration(agent.policy, env.action_spec_unbatched, sigma=0.2, eps=0.5)
    td = explore(env.reset())
    assert td["action"].shape == (3, 4) and td["action"].abs().max() <= 1.0


def test_penalty_holders_are_the_envs_reward_and_hers():
    cfg = parse_config({"task": {"name": "FetchMovingObstacle"}, "method": {"name": "hgg", "eta": -3.0},
                        "hidden": 8})
    env = make_task_env(cfg, 1, 0)
    her = reward_fn(cfg, 0.05)
    holders = penalty_holders(env, her)
    assert len(holders) == 2 and all(isinstance(h, CollisionPenaltyReward) for h in holders)
    assert holders[0] in list(env.transform.modules()) and holders[1] is her.__self__
    cfg = parse_config({"task": {"name": "FetchPush"}, "method": {"name": "her"}, "hidden": 8})
    assert penalty_holders(make_task_env(cfg, 1, 0), reward_fn(cfg, 0.05)) == []


def test_replay_keys_never_store_pixels():
    cfg = parse_config({"task": {"name": "FetchMovingObstacle"}, "method": {"name": "bbox_hgg"}})
    keys = replay_keys(cfg)
    assert "pixels" not in keys and ("next", "pixels") not in keys
    assert set(policy_keys(cfg)) <= set(keys) and {"action", "collision", ("next", "reward"), ("next", "done")} <= set(keys)
    assert ("next", "action") not in keys


def test_total_cycles_is_the_smaller_budget():
    base = {"task": {"name": "FetchPush", "epochs": 3}, "method": {"name": "her"}, "cycles": 10}
    assert parse_config(base).total_cycles == 30
    assert parse_config({**base, "max_cycles": 7}).total_cycles == 7
    assert parse_config({**base, "max_cycles": 70}).total_cycles == 30


def test_replay_dirs_links_from_the_latest_checkpoints(tmp_path):
    seen = []

    class Buffer:
        def save_to(self, path, link_from=()):
            seen.append([p.parent.name for p in link_from])
            path.mkdir(exist_ok=True)
            (path / "replay.json").write_text("{}")

    save_checkpoint(tmp_path, 1, {"a": 1}, extra_dirs=replay_dirs(Buffer(), tmp_path))
    save_checkpoint(tmp_path, 2, {"a": 2}, extra_dirs=replay_dirs(Buffer(), tmp_path))
    assert seen == [[], ["latest-000001"]]
