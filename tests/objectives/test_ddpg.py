"""HERDDPGLoss: equals TorchRL's DDPGLoss maths, plus the target clip and action L2; targets follow SoftUpdate."""
from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict
from torchrl.objectives import SoftUpdate

from bbhgg.modules import InputNormalizer, RunningNorm, make_actor_critic
from bbhgg.objectives import HERDDPGLoss


def batch(b=16, seed=0):
    g = torch.Generator().manual_seed(seed)
    r = lambda *s: torch.randn(*s, generator=g)  # noqa: E731
    return TensorDict({"observation": r(b, 25), "desired_goal": r(b, 3), "action": torch.rand(b, 4, generator=g) * 2 - 1,
                       "next": {"observation": r(b, 25), "desired_goal": r(b, 3), "reward": -torch.ones(b, 1),
                                "terminated": torch.zeros(b, 1, dtype=torch.bool),
                                "done": torch.zeros(b, 1, dtype=torch.bool)}}, [b])


def build(**kw):
    torch.manual_seed(0)
    n = InputNormalizer(["observation", "desired_goal"], [25, 3])
    policy, actor, critic = make_actor_critic(n, 4)
    return n, policy, actor, critic, HERDDPGLoss(actor, critic, n, **kw)


def stock(loss, n, td):
    td = td.clone()
    td["policy_input"] = n.normalize(td)
    td["next", "policy_input"] = n.normalize(td, ("next",))
    return loss.loss_value(td)[0], loss.loss_actor(td)[0]


def test_matches_torchrl_ddpg_without_clip_and_l2():
    n, _, actor, critic, loss = build(q_min=-1e9, q_max=1e9, action_l2=0.0)
    n.update(batch(seed=3))
    opt = torch.optim.Adam(loss.parameters(), 1e-3)
    up = SoftUpdate(loss, tau=0.05)
    for i in range(3):
        out = loss(batch(seed=i))
        (out["loss_actor"] + out["loss_value"]).backward()
        opt.step()
        opt.zero_grad()
        up.step()
    td = batch(seed=9)
    lv, la = stock(loss, n, td)
    out = loss(td)
    torch.testing.assert_close(out["loss_value"], lv)
    torch.testing.assert_close(out["loss_actor"], la)


def test_target_clip_and_action_l2():
    n, _, actor, critic, loss = build(action_l2=0.0)
    td = batch()
    with torch.no_grad():  # make the target critic predict +100 everywhere: the clip must hold it at q_max = 0
        loss.target_value_network_params["module", "net", "6", "bias"].fill_(100.0)
    out = loss(td)
    torch.testing.assert_close(out["target_value"], torch.tensor(-1.0))  # r + gamma * clip(100) = -1 + 0
    _, _, _, _, loss_l2 = build(action_l2=1.0)
    x = n.normalize(td)
    pi = loss_l2._actor(x)
    diff = loss_l2(td)["loss_actor"] - loss(td)["loss_actor"]
    torch.testing.assert_close(diff, pi.pow(2).mean().detach(), atol=1e-6, rtol=1e-5)
    assert loss.q_min == pytest.approx(-50.0)
    assert build(q_min=-250.0)[-1].q_min == -250.0


def test_actor_loss_gives_the_critic_no_gradient():
    n, _, actor, critic, loss = build()
    loss(batch())["loss_actor"].backward()
    assert all(p.grad is None or p.grad.abs().sum() == 0 for p in critic.parameters())
    assert any(p.grad is not None and p.grad.abs().sum() > 0 for p in actor.parameters())
    assert all(p.requires_grad for p in critic.parameters())


def test_targets_follow_soft_update_and_normalizer_is_not_averaged():
    n, _, actor, critic, loss = build()
    n.update(batch(seed=1))
    mean = n.norm.mean.clone()
    up = SoftUpdate(loss, tau=0.05)
    with torch.no_grad():
        for p in actor.parameters():
            p.add_(1.0)
    before = loss._target_actor.net[0].weight.clone()
    up.step()
    after = loss._target_actor.net[0].weight
    torch.testing.assert_close(after, 0.95 * before + 0.05 * actor.module.net[0].weight)
    torch.testing.assert_close(n.norm.mean, mean)
    assert not any("norm" in k for k in loss.target_actor_network_params.keys(True, True))


def test_running_norm():
    norm = RunningNorm(3)
    x = torch.randn(1000, 3) * torch.tensor([1.0, 10.0, 0.0]) + torch.tensor([5.0, -2.0, 7.0])
    norm.update(x[:500])
    norm.update(x[500:])
    torch.testing.assert_close(norm.mean, x.mean(0), atol=1e-4, rtol=1e-4)
    torch.testing.assert_close(norm.std[:2], x.std(0, unbiased=False)[:2], atol=1e-3, rtol=1e-3)
    assert norm.std[2] == pytest.approx(0.01)           # the std floor
    out = norm(torch.tensor([[5.0, -2.0, 8.0]]))
    assert out[0, 2] == 5.0                            # the clip
    assert "mean" in norm.state_dict() and "count" in norm.state_dict()
