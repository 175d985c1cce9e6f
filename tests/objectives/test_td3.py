"""HERTD3Loss: TorchRL's TD3Loss maths, plus the target-Q clip and the action L2 term; smoothing noise clipped;
the min of the critics in the target; targets follow SoftUpdate."""
from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict
from torchrl.objectives import SoftUpdate

from bbhgg.modules import InputNormalizer, make_actor_critic
from bbhgg.objectives import HERTD3Loss, independent_critics


@pytest.fixture(autouse=True)
def one_thread():
    """Small networks: one intra-op thread (two threads on a busy 2-core machine are ~100x slower here)."""
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)


def batch(b=16, seed=0, terminated=False):
    g = torch.Generator().manual_seed(seed)
    r = lambda *s: torch.randn(*s, generator=g)  # noqa: E731
    return TensorDict({"observation": r(b, 25), "desired_goal": r(b, 3), "action": torch.rand(b, 4, generator=g) * 2 - 1,
                       "next": {"observation": r(b, 25), "desired_goal": r(b, 3), "reward": -torch.ones(b, 1),
                                "terminated": torch.full((b, 1), terminated),
                                "done": torch.full((b, 1), terminated)}}, [b])


def build(hidden=32, **kw):
    torch.manual_seed(0)
    n = InputNormalizer(["observation", "desired_goal"], [25, 3])
    policy, actor, critic = make_actor_critic(n, 4, hidden=hidden)
    return n, actor, critic, HERTD3Loss(actor, critic, n, **kw)


def with_inputs(n, td):
    td = td.clone()
    td["policy_input"] = n.normalize(td)
    td["next", "policy_input"] = n.normalize(td, ("next",))
    return td


def constant_target_critics(loss, values):
    """Make target critic i predict values[i] everywhere (zero last-layer kernel, that bias)."""
    with torch.no_grad():
        last = loss.target_qvalue_network_params["module", "net", "6"]
        last["weight"].zero_()
        last["bias"].copy_(torch.tensor(values, dtype=torch.float32)[:, None])


def test_matches_torchrl_td3_without_clip_and_l2():
    n, _, _, loss = build(q_min=-1e9, q_max=1e9, action_l2=0.0)
    n.update(batch(seed=3))
    opt = torch.optim.Adam(loss.parameters(), 1e-3)
    up = SoftUpdate(loss, tau=0.05)
    for i in range(3):
        out = loss(batch(seed=i))
        (out["loss_actor"] + out["loss_qvalue"]).backward()
        opt.step()
        opt.zero_grad()
        up.step()
    td = batch(seed=9)
    torch.manual_seed(5)                                   # the same smoothing noise for both
    lv, _ = super(HERTD3Loss, loss).value_loss(with_inputs(n, td))
    la, _ = super(HERTD3Loss, loss).actor_loss(with_inputs(n, td))
    torch.manual_seed(5)
    out = loss(td)
    torch.testing.assert_close(out["loss_qvalue"], lv)
    torch.testing.assert_close(out["loss_actor"], la)


def test_two_independent_critics_with_the_builders_init():
    n, actor, critic, loss = build()
    w = loss.qvalue_network_params["module", "net", "0", "weight"]
    assert w.shape[0] == 2 and not torch.equal(w[0], w[1])
    assert loss.qvalue_network_params["module", "net", "0", "bias"].abs().sum() == 0
    torch.testing.assert_close(w[0], critic.module.net[0].weight.detach())   # the first is the critic passed
    bound = (6 / (w.shape[1] + w.shape[2])) ** 0.5                              # Glorot-uniform for both
    assert w.abs().max() <= bound and w[1].abs().max() > 0.9 * bound
    with pytest.raises(ValueError):
        independent_critics(critic, 0)


def test_fast_critic_path_equals_the_generic_vmap_path():
    n, _, _, loss = build()
    td = batch()
    x = n.normalize(td)
    fast = loss.q_values(x, td["action"])
    steps, loss._steps = loss._steps, None
    try:
        generic = loss.q_values(x, td["action"])
    finally:
        loss._steps = steps
    assert fast.shape == (2, 16, 1)
    torch.testing.assert_close(fast, generic)


def test_smoothing_noise_is_clipped_and_scaled_to_the_action_range():
    n, _, _, loss = build(policy_noise=10.0, noise_clip=0.5)
    x = n.normalize(batch(b=512))
    with torch.no_grad():                                  # a target actor that outputs 0: a' = clipped noise
        loss.target_actor_network_params["module", "net", "6", "weight"].zero_()
        loss.target_actor_network_params["module", "net", "6", "bias"].zero_()
        a = loss.smoothed_target_action(x)
    assert a.abs().max() == pytest.approx(0.5) and (a.abs() == 0.5).float().mean() > 0.9
    # bounds (-2, 2): half-range 2, so sigma = 0.2 * 2 and the clip 0.5 * 2
    _, _, _, wide = build(bounds=(-2.0, 2.0), policy_noise=0.2, noise_clip=0.5)
    assert float(wide.policy_noise) == pytest.approx(0.4) and float(wide.noise_clip) == pytest.approx(1.0)
    with torch.no_grad():
        wide.target_actor_network_params["module", "net", "6", "weight"].zero_()
        wide.target_actor_network_params["module", "net", "6", "bias"].fill_(10.0)   # tanh -> 1
        a = wide.smoothed_target_action(x)
    noise = a - 1.0
    assert noise.abs().max() <= 1.0 + 1e-6 and noise.abs().max() > 0.9    # clipped at 1, reached
    assert noise.std() == pytest.approx(0.4, rel=0.1)


def test_target_is_the_min_of_the_critics_then_clipped():
    n, _, _, loss = build(action_l2=0.0)
    td = batch()
    constant_target_critics(loss, [-3.0, -7.0])
    torch.testing.assert_close(loss(td)["target_value"], torch.tensor(-1.0 + 0.98 * -7.0))
    constant_target_critics(loss, [-9.0, -2.0])
    torch.testing.assert_close(loss(td)["target_value"], torch.tensor(-1.0 + 0.98 * -9.0))
    constant_target_critics(loss, [100.0, 50.0])           # above q_max = 0: clipped to 0
    torch.testing.assert_close(loss(td)["target_value"], torch.tensor(-1.0))
    constant_target_critics(loss, [-1000.0, -900.0])       # below q_min = -50
    torch.testing.assert_close(loss(td)["target_value"], torch.tensor(-1.0 + 0.98 * -50.0))
    _, _, _, own = build(q_min=-20.0)
    constant_target_critics(own, [-1000.0, -900.0])
    torch.testing.assert_close(own(td)["target_value"], torch.tensor(-1.0 + 0.98 * -20.0))
    constant_target_critics(own, [-1000.0, -900.0])        # a terminal step has no bootstrap
    torch.testing.assert_close(own(batch(terminated=True))["target_value"], torch.tensor(-1.0))
    with pytest.raises(ValueError):
        build(q_min=1.0)


def test_critic_loss_sums_both_critics_and_actor_uses_the_first_with_l2():
    n, _, _, loss = build(action_l2=0.5)
    td = batch()
    torch.manual_seed(1)
    out = loss(td)
    x = n.normalize(td)
    q = loss.q_values(x, td["action"])
    pi = loss._actor(x)
    q1 = loss.q_values(x, pi)[0]
    torch.testing.assert_close(out["loss_actor"], -q1.mean() + 0.5 * pi.pow(2).mean())
    # the critic loss: sum over the two critics of their mean squared error against the same target
    torch.manual_seed(1)
    a_next = loss.smoothed_target_action(n.normalize(td, ("next",)))
    qn = loss.q_values(n.normalize(td, ("next",)), a_next, loss.target_qvalue_network_params).min(0).values
    y = -1.0 + 0.98 * qn.clamp(loss.q_min, 0.0)
    torch.testing.assert_close(out["loss_qvalue"], ((q - y) ** 2).mean((1, 2)).sum())


def test_actor_loss_gives_the_critics_no_gradient_and_critic_only_step():
    n, actor, _, loss = build()
    loss(batch())["loss_actor"].backward()
    assert all(p.grad is None or p.grad.abs().sum() == 0 for p in loss.qvalue_network_params.values(True, True))
    assert all(p.grad is not None and p.grad.abs().sum() > 0 for p in actor.parameters())
    actor.zero_grad(set_to_none=True)
    out = loss(batch(), actor=False)
    assert "loss_actor" not in out.keys()
    out["loss_qvalue"].backward()
    assert all(p.grad is None for p in actor.parameters())
    assert all(p.grad is not None for p in loss.qvalue_network_params.values(True, True))


def test_targets_follow_soft_update_and_value_is_the_clipped_min():
    n, actor, _, loss = build()
    up = SoftUpdate(loss, tau=0.05)
    with torch.no_grad():
        for p in loss.qvalue_network_params.values(True, True):
            p.add_(1.0)
    before = loss.target_qvalue_network_params["module", "net", "0", "weight"].clone()
    up.step()
    torch.testing.assert_close(loss.target_qvalue_network_params["module", "net", "0", "weight"],
                               0.95 * before + 0.05 * loss.qvalue_network_params["module", "net", "0", "weight"])
    x = n.normalize(batch())
    v = loss.value(x)
    q = loss.q_values(x, loss._actor(x))
    torch.testing.assert_close(v, q.min(0).values.clamp(loss.q_min, 0.0))
    assert not any("norm" in k for k in loss.target_actor_network_params.keys(True, True))


@pytest.mark.parametrize("path", ["batched matmul", "vmap"])
def test_actor_step_through_the_first_critic_alone_matches_all_critics(path):
    """The actor loss runs Q_1 alone (its slice of the stacked weights): the same loss and actor gradient as
    taking the first of every critic's output."""
    n, actor, _, loss = build()
    if path == "vmap":
        loss._steps = None
    td = batch()
    out = loss(td)
    grads = torch.autograd.grad(out["loss_actor"], list(actor.parameters()))
    x = n.normalize(td)
    pi = loss._actor(x)
    q1 = loss.q_values(x, pi, loss._cached_detach_qvalue_network_params)[0]     # every critic, then the first
    ref = -q1.mean() + pi.pow(2).mean()
    torch.testing.assert_close(out["loss_actor"], ref)
    for g, r in zip(grads, torch.autograd.grad(ref, list(actor.parameters()))):
        torch.testing.assert_close(g, r)
