"""Learners: DDPG bit-identical to ddpg_update + SoftUpdate; TD3's delayed actor, its resumable counter, and that
it learns a toy problem."""
from __future__ import annotations

import copy

import pytest
import torch
from tensordict import TensorDict
from torchrl.objectives import SoftUpdate

from bbhgg.modules import InputNormalizer, make_actor_critic
from bbhgg.objectives import HERDDPGLoss
from bbhgg.train.learner import LEARNERS, DDPGLearner, LearnerConfig, TD3Learner, make_learner
from bbhgg.train.update import ddpg_update, make_optimizers


@pytest.fixture(autouse=True)
def one_thread():
    """Small networks: one intra-op thread (two threads on a busy 2-core machine are ~100x slower here)."""
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)


def batch(n=32, seed=0):
    g = torch.Generator().manual_seed(seed)
    r = lambda *s: torch.randn(*s, generator=g)  # noqa: E731
    return TensorDict({
        "observation": r(n, 25), "desired_goal": r(n, 3), "action": torch.rand(n, 4, generator=g) * 2 - 1,
        "next": {"observation": r(n, 25), "desired_goal": r(n, 3),
                 "reward": -(torch.rand(n, 1, generator=g) < 0.7).float(),
                 "terminated": torch.zeros(n, 1, dtype=torch.bool), "done": torch.zeros(n, 1, dtype=torch.bool)}}, [n])


def nets(seed=0, hidden=32):
    torch.manual_seed(seed)
    norm = InputNormalizer(["observation", "desired_goal"], [25, 3])
    norm.update(batch(seed=99))
    _, actor, critic = make_actor_critic(norm, 4, hidden=hidden)
    return norm, actor, critic


def flat(sd):
    """Every tensor of a (nested) state dict, by path."""
    out = {}
    def walk(prefix, v):
        if isinstance(v, dict):
            for k, w in v.items():
                walk(f"{prefix}/{k}", w)
        elif isinstance(v, (list, tuple)):
            for i, w in enumerate(v):
                walk(f"{prefix}/{i}", w)
        elif isinstance(v, torch.Tensor):
            out[prefix] = v
        else:
            out[prefix] = v
    walk("", sd)
    return out


def assert_identical(a, b):
    fa, fb = flat(a), flat(b)
    assert fa.keys() == fb.keys()
    for k in fa:
        if isinstance(fa[k], torch.Tensor):
            assert torch.equal(fa[k], fb[k]), k
        else:
            assert fa[k] == fb[k], k


def test_ddpg_learner_is_bit_identical_to_ddpg_update_and_soft_update():
    """Today's recipe: HERDDPGLoss, make_optimizers, ddpg_update per batch, SoftUpdate(tau) after each group."""
    norm, actor, critic = nets()
    loss = HERDDPGLoss(actor, critic, norm, gamma=0.98, action_l2=1.0, q_min=-150.0)
    target_update = SoftUpdate(loss, tau=0.05)
    opt_a, opt_c = make_optimizers(loss, 1e-3, 1e-3)
    norm2, actor2, critic2 = nets()
    learner = make_learner(LearnerConfig(name="ddpg", lr_actor=1e-3, lr_critic=1e-3, tau=0.05), actor2, critic2,
                           norm2, gamma=0.98, action_l2=1.0, q_min=-150.0)
    assert isinstance(learner, DDPGLearner)
    assert_identical(loss.state_dict(), learner.loss.state_dict())
    for group in range(4):
        for k in range(3):
            b = batch(seed=10 * group + k)
            out = ddpg_update(loss, b, opt_a, opt_c)
            out2 = learner.update(b.clone())
            assert_identical(out.to_dict(), out2.to_dict())
        target_update.step()
        learner.target_update()
    state = learner.state_dict()
    assert state["learner"] == {"name": "ddpg", "updates": 12}
    assert_identical({"loss": loss.state_dict(), "opt_actor": opt_a.state_dict(), "opt_critic": opt_c.state_dict()},
                     {k: state[k] for k in ("loss", "opt_actor", "opt_critic")})
    assert not torch.equal(loss.state_dict()["actor_network_params.module.net.0.weight"],
                           nets()[1].module.net[0].weight)   # it did move


def test_ddpg_learner_loads_a_checkpoint_from_before_learners():
    norm, actor, critic = nets()
    a = make_learner(LearnerConfig(), actor, critic, norm)
    a.update(batch())
    legacy = copy.deepcopy({"loss": a.loss.state_dict(), "opt_actor": a.opt_actor.state_dict(),
                            "opt_critic": a.opt_critic.state_dict()})
    b = make_learner(LearnerConfig(), *nets(seed=1)[1:], nets(seed=1)[0])
    b.load_state_dict(legacy)
    assert_identical(a.loss.state_dict(), b.loss.state_dict())
    assert b.updates == 0
    td3 = make_learner(LearnerConfig(name="td3"), *nets()[1:], nets()[0])
    with pytest.raises(ValueError, match="'ddpg' learner's state"):
        td3.load_state_dict(a.state_dict())
    with pytest.raises(ValueError, match="'td3' learner's state"):
        b.load_state_dict(td3.state_dict())


def _actor_critic_vectors(learner):
    return (torch.cat([p.detach().flatten() for p in learner.loss.actor_network_params.values(True, True)]),
            torch.cat([p.detach().flatten() for p in learner.loss.qvalue_network_params.values(True, True)]))


@pytest.mark.parametrize("delay", [1, 2, 3])
def test_td3_steps_the_actor_every_policy_delay_updates_only(delay):
    norm, actor, critic = nets()
    learner = make_learner(LearnerConfig(name="td3", policy_delay=delay), actor, critic, norm)
    assert isinstance(learner, TD3Learner)
    moved_actor = []
    for k in range(1, 7):
        a0, c0 = _actor_critic_vectors(learner)
        out = learner.update(batch(seed=k))
        a1, c1 = _actor_critic_vectors(learner)
        moved_actor.append(not torch.equal(a0, a1))
        assert not torch.equal(c0, c1)                              # the critics every step
        assert bool(out["actor_updated"]) == (k % delay == 0)
        assert torch.isfinite(out["loss_value"]) and torch.isfinite(out["target_value"])
    assert moved_actor == [k % delay == 0 for k in range(1, 7)]
    assert learner.actor_updates == 6 // delay and learner.updates == 6
    if delay > 1:                                                  # before the first actor step: NaN, then carried
        fresh = make_learner(LearnerConfig(name="td3", policy_delay=delay), *nets()[1:], nets()[0])
        assert torch.isnan(fresh.update(batch())["loss_actor"])


def test_td3_targets_move_only_at_target_update():
    norm, actor, critic = nets()
    learner = make_learner(LearnerConfig(name="td3", tau=0.1), actor, critic, norm)
    t0 = learner.loss.target_qvalue_network_params.clone()
    for k in range(4):
        learner.update(batch(seed=k))
    assert all(torch.equal(x, y) for x, y in zip(t0.values(True, True),
                                                 learner.loss.target_qvalue_network_params.values(True, True)))
    learner.target_update()
    live = learner.loss.qvalue_network_params
    for x, y, z in zip(t0.values(True, True), learner.loss.target_qvalue_network_params.values(True, True),
                       live.values(True, True)):
        torch.testing.assert_close(y, 0.9 * x + 0.1 * z.detach())


def test_td3_state_dict_round_trip_resumes_the_delay_phase():
    norm, actor, critic = nets()
    a = make_learner(LearnerConfig(name="td3", policy_delay=2), actor, critic, norm)
    for k in range(3):                                             # actor steps at updates 2 (and next at 4)
        a.update(batch(seed=k))
    state = copy.deepcopy(a.state_dict())   # as read back from a checkpoint: torch's optimiser state_dict shares
    assert state["learner"] == {"name": "td3", "updates": 3, "actor_updates": 1}   # its tensors with the optimiser
    norm_b, actor_b, critic_b = nets(seed=7)                       # other weights: all must come from the state
    b = make_learner(LearnerConfig(name="td3", policy_delay=2), actor_b, critic_b, norm_b)
    b.load_state_dict(state)
    assert (b.updates, b.actor_updates) == (3, 1)
    rng = torch.get_rng_state()
    out_a = [a.update(batch(seed=10 + k)) for k in range(3)]
    torch.set_rng_state(rng)                                       # the same smoothing noise
    out_b = [b.update(batch(seed=10 + k)) for k in range(3)]
    assert [bool(o["actor_updated"]) for o in out_b] == [True, False, True]
    for x, y in zip(out_a, out_b):
        assert_identical(x.to_dict(), y.to_dict())
    assert_identical(a.state_dict(), b.state_dict())


def test_learner_config_validation_and_learning_rates():
    assert set(LEARNERS) >= {"ddpg", "td3"}
    for bad in ({"lr_actor": 0.0}, {"tau": 0.0}, {"tau": 1.5}, {"policy_delay": 0}, {"policy_delay": 1.5},
                {"policy_noise": -0.1}, {"critics": 0}):
        with pytest.raises(ValueError):
            LearnerConfig(name="td3", **bad)
    with pytest.raises(ValueError, match="config names 'td3'"):
        norm, actor, critic = nets()
        DDPGLearner(HERDDPGLoss(actor, critic, norm), LearnerConfig(name="td3"))
    learner = make_learner(LearnerConfig(), *nets()[1:], nets()[0])
    learner.set_learning_rates(lr_actor=1e-4)
    assert learner.opt_actor.param_groups[0]["lr"] == 1e-4 and learner.opt_critic.param_groups[0]["lr"] == 1e-3
    assert LearnerConfig(name="td3").to_dict()["policy_noise"] == 0.2
    with pytest.raises(ValueError, match="precision must be one of float32, bfloat16, auto"):
        LearnerConfig(precision="float16")
    assert LearnerConfig().precision == "float32" and make_learner(LearnerConfig(), *nets()[1:], nets()[0]).dtype \
        == torch.float32


# --- precision: bfloat16 autocast in the updates' forward passes ---------------------------------------------
def test_the_networks_float32_forward_is_the_plain_sequential_and_their_output_layer_stays_float32_under_autocast():
    norm, actor, critic = nets(hidden=64)
    x = norm.normalize(batch())
    a = actor.module(x)
    assert torch.equal(a, torch.tanh(actor.module.net(x)))                    # bit for bit the plain forward
    q = critic.module(x, a)
    assert torch.equal(q, critic.module.net(torch.cat([x, a], -1)))
    with torch.autocast("cpu", dtype=torch.bfloat16):
        a16, q16 = actor.module(x), critic.module(x, a)
        hidden = actor.module.net[:-1](x)
    assert hidden.dtype == torch.bfloat16                                     # the hidden layers ran in bf16
    assert a16.dtype == q16.dtype == torch.float32                            # the output layers in fp32
    assert not torch.equal(q16, q) and torch.allclose(q16, q, atol=0.05, rtol=0.02)


@pytest.mark.parametrize("name", ["ddpg", "td3"])
def test_a_bfloat16_learner_updates_float32_parameters_close_to_the_float32_learner(name):
    """bfloat16: the forward under autocast (outputs and losses fp32), parameters, gradients and Adam's state
    stay fp32; the steps are close to the fp32 learner's, and not the same (the products did run in bf16)."""
    def make(precision):
        norm, actor, critic = nets(hidden=64)
        return make_learner(LearnerConfig(name=name, precision=precision), actor, critic, norm, q_min=-50.0)
    f32, bf16 = make("float32"), make("bfloat16")
    assert bf16.dtype == torch.bfloat16 and f32.dtype == torch.float32
    for k in range(4):
        b = batch(seed=k)
        torch.manual_seed(k)                    # TD3's smoothing noise: the same draws for both
        o32 = f32.update(b.clone())
        torch.manual_seed(k)
        o16 = bf16.update(b.clone())
        for key in ("loss_value", "target_value", "pred_value"):
            assert o16[key].dtype == torch.float32 and torch.isfinite(o16[key]).all(), key
            assert torch.allclose(o16[key], o32[key], rtol=0.05, atol=0.02), (key, o16[key], o32[key])
    s32, s16 = flat(f32.state_dict()), flat(bf16.state_dict())
    moved = [k for k, v in s16.items() if isinstance(v, torch.Tensor) and v.is_floating_point()]
    assert moved and all(s16[k].dtype == s32[k].dtype for k in moved)       # no state changed its dtype
    assert all(s16[k].dtype == torch.float32 for k in moved if "param" in k or "/state/" in k)
    assert any(not torch.equal(s16[k], s32[k]) for k in moved)
    # Adam's first steps are about lr per weight whatever the gradient's size, so compare where the weights went:
    # the bf16 learner's steps point the way the fp32 learner's do
    start = flat(make("float32").state_dict())
    live = [k for k in moved if "param" in k and "target" not in k]
    d16, d32 = (torch.cat([(s[k] - start[k]).flatten() for k in live]) for s in (s16, s32))
    assert torch.nn.functional.cosine_similarity(d16, d32, dim=0) > 0.9
    assert 0.8 < d16.norm() / d32.norm() < 1.25


def test_auto_precision_follows_the_cpu_and_its_override(monkeypatch):
    from bbhgg._precision import resolve_precision

    monkeypatch.setenv("BBHGG_FAST_DTYPE", "bfloat16")
    assert make_learner(LearnerConfig(precision="auto"), *nets()[1:], nets()[0]).dtype == torch.bfloat16
    assert resolve_precision("auto", "cuda") == torch.float32                 # a GPU keeps float32
    monkeypatch.setenv("BBHGG_FAST_DTYPE", "float32")
    assert make_learner(LearnerConfig(precision="auto"), *nets()[1:], nets()[0]).dtype == torch.float32


def bandit_batch(n, g):
    """A one-step continuous bandit: reward -min(1, |a - goal| / 0.5) for a uniformly random action, terminal."""
    goal = torch.rand(n, 2, generator=g) - 0.5
    a = torch.rand(n, 2, generator=g) * 2 - 1
    r = -((a - goal).norm(dim=-1, keepdim=True) / 0.5).clamp(max=1.0)
    obs = torch.zeros(n, 1)
    return TensorDict({"observation": obs, "desired_goal": goal, "action": a,
                       "next": {"observation": obs, "desired_goal": goal, "reward": r,
                                "terminated": torch.ones(n, 1, dtype=torch.bool),
                                "done": torch.ones(n, 1, dtype=torch.bool)}}, [n])


@pytest.mark.parametrize("name,precision", [("td3", "float32"), ("ddpg", "float32"), ("ddpg", "bfloat16")])
def test_learns_a_one_step_continuous_bandit(name, precision):
    """The actor must learn to put its action on the goal from random-action data (seconds)."""
    torch.manual_seed(0)
    g = torch.Generator().manual_seed(0)
    norm = InputNormalizer(["observation", "desired_goal"], [1, 2])
    norm.update(bandit_batch(4096, g))
    _, actor, critic = make_actor_critic(norm, 2, hidden=64, depth=2)
    learner = make_learner(LearnerConfig(name=name, tau=0.05, precision=precision), actor, critic, norm, gamma=0.9,
                           action_l2=0.0, q_min=-1.0)
    test = bandit_batch(512, torch.Generator().manual_seed(1))

    def error():
        with torch.no_grad():
            return (learner.loss._actor(norm.normalize(test)) - test["desired_goal"]).norm(dim=-1).mean().item()

    before = error()
    for k in range(600):
        learner.update(bandit_batch(128, g))
        if k % 10 == 9:
            learner.target_update()
    after = error()
    assert before > 0.2 and after < 0.1, (before, after)


def test_train_cycle_is_groups_of_updates_with_a_target_update_after_each():
    """train_cycle(sample, groups, per_group) == the recipe's loop: per_group updates, then a soft target update."""
    def make():
        norm, actor, critic = nets()
        return make_learner(LearnerConfig(name="ddpg", lr_actor=1e-3, lr_critic=1e-3, tau=0.05), actor, critic, norm,
                            gamma=0.98, action_l2=1.0, q_min=-150.0)
    a, b = make(), make()
    batches = iter([batch(seed=s) for s in range(6)])
    stats = a.train_cycle(lambda: next(batches).clone(), 2, 3)
    outs = []
    for group in range(2):
        for k in range(3):
            out = b.update(batch(seed=3 * group + k))
        outs.append(out)
        b.target_update()
    assert_identical(a.loss.state_dict(), b.loss.state_dict())
    expected = torch.stack(outs).mean()
    assert all(torch.equal(stats[k], expected[k]) for k in ("loss_actor", "loss_value", "q_pi", "target_value"))
    assert a.train_cycle(lambda: pytest.fail("no sample"), 0, 3) is None


@pytest.mark.parametrize("name", ["ddpg", "td3"])
def test_an_average_of_the_actor_follows_the_target_updates_and_changes_no_update(name):
    """average_actor: the updates are bit-identical with and without it; the average is the EMA of the actor after
    each target update (decay 1 - 1 / horizon, the first update a copy); it survives a state-dict round trip."""
    def make():
        norm, actor, critic = nets()
        return make_learner(LearnerConfig(name=name), actor, critic, norm, q_min=-50.0), actor
    (plain, _), (averaged, actor) = make(), make()
    avg = averaged.average_actor(actor, horizon=4)
    expected = None
    for group in range(3):
        for k in range(2):
            b = batch(seed=10 * group + k)
            torch.manual_seed(k)                       # TD3's target smoothing noise: the same draws for both
            o1 = plain.update(b.clone())
            torch.manual_seed(k)
            o2 = averaged.update(b.clone())
            assert all(torch.equal(o1[k].nan_to_num(), o2[k].nan_to_num()) for k in o1.keys())
        plain.target_update()
        averaged.target_update()
        live = [p.detach().clone() for p in actor.parameters()]
        expected = live if expected is None else [e + (w - e) / 4 for e, w in zip(expected, live)]
        assert all(torch.allclose(a, e, atol=1e-6) for a, e in zip(avg.actor.parameters(), expected))
    assert_identical(plain.loss.state_dict(), averaged.loss.state_dict())
    trained = list(averaged.loss.actor_network_params.values(True, True))   # the module averaged is the live actor
    assert len(trained) == len(live) and all(torch.equal(t, w) for t, w in zip(trained, live))
    assert not torch.equal(live[0], nets()[1].module.net[0].weight)       # and it did learn
    state = averaged.state_dict()
    assert state["actor_average"]["updates"] == 3 and state["actor_average"]["horizon"] == 4.0
    (fresh, actor2) = make()
    fresh.average_actor(actor2, horizon=4)
    fresh.load_state_dict(state)
    assert_identical(fresh.state_dict(), state)
    with pytest.raises(ValueError, match="keeps an average of the actor; the state has none"):
        fresh.load_state_dict(plain.state_dict())
    with pytest.raises(ValueError, match="horizon is 5.0 updates"):
        other, actor3 = make()
        other.average_actor(actor3, horizon=5)
        other.load_state_dict(state)
    assert "actor_average" not in plain.state_dict()


def test_the_average_s_horizon_is_checked():
    from bbhgg.train.averaging import ActorAverage

    _, actor, _ = nets()
    with pytest.raises(ValueError, match="horizon must be a number of updates >= 1"):
        ActorAverage(actor, 0.5)
    avg = ActorAverage(actor, 1)                  # horizon 1: the last actor
    with torch.no_grad():
        next(actor.parameters()).add_(1.0)
    avg.update()
    avg.update()
    assert torch.equal(next(avg.actor.parameters()), next(actor.parameters())) and avg.decay == 0.0
