"""The DDPG update step: fused Adam is the same maths as torch's default Adam, and an update moves only what it must."""
from __future__ import annotations

import copy

import pytest
import torch
from tensordict import TensorDict

from bbhgg.modules import InputNormalizer, make_actor_critic
from bbhgg.objectives import HERDDPGLoss
from bbhgg.train.update import ddpg_update, make_optimizers


def _batch(n: int = 64) -> TensorDict:
    g = torch.Generator().manual_seed(0)
    return TensorDict({
        "observation": torch.randn(n, 25, generator=g), "desired_goal": torch.randn(n, 3, generator=g),
        "action": torch.rand(n, 4, generator=g) * 2 - 1,
        "next": {"observation": torch.randn(n, 25, generator=g), "desired_goal": torch.randn(n, 3, generator=g),
                 "reward": -torch.ones(n, 1), "terminated": torch.zeros(n, 1, dtype=torch.bool),
                 "done": torch.zeros(n, 1, dtype=torch.bool)}}, [n])


def _loss(seed: int = 0) -> HERDDPGLoss:
    torch.manual_seed(seed)
    norm = InputNormalizer(["observation", "desired_goal"], [25, 3])
    _, actor, critic = make_actor_critic(norm, 4, hidden=32)
    return HERDDPGLoss(actor, critic, norm)


def test_fused_adam_matches_default_adam():
    a, b = _loss(), _loss()
    opts_a, opts_b = make_optimizers(a, fused=True), make_optimizers(b, fused=False)
    assert opts_a[0].defaults["fused"] and not opts_b[0].defaults.get("fused")
    batch = _batch()
    for _ in range(5):
        ddpg_update(a, batch, *opts_a)
        ddpg_update(b, batch, *opts_b)
    for (k, pa), pb in zip(a.actor_network_params.items(True, True), b.actor_network_params.values(True, True)):
        torch.testing.assert_close(pa, pb, rtol=1e-4, atol=1e-6, msg=f"actor {k}")
    for pa, pb in zip(a.value_network_params.values(True, True), b.value_network_params.values(True, True)):
        torch.testing.assert_close(pa, pb, rtol=1e-4, atol=1e-6)


def test_update_moves_live_networks_not_targets():
    loss = _loss()
    opts = make_optimizers(loss)
    live = copy.deepcopy(loss.actor_network_params.clone())
    target = loss.target_actor_network_params.clone()
    out = ddpg_update(loss, _batch(), *opts)
    assert torch.isfinite(out["loss_value"]) and torch.isfinite(out["loss_actor"])
    moved = [not torch.equal(x, y) for x, y in zip(live.values(True, True), loss.actor_network_params.values(True, True))]
    assert all(moved)
    for x, y in zip(target.values(True, True), loss.target_actor_network_params.values(True, True)):
        assert torch.equal(x, y)


def test_sync_module_copies_parameters_and_normaliser_buffers():
    """The acting copy of the policy (CPU) follows the learner's policy, normaliser statistics included."""
    from bbhgg.train.update import sync_module

    loss = _loss()
    policy = loss.normalizer  # a module with float64 running sums and float32 mean/std buffers
    copy_ = copy.deepcopy(policy)
    policy.update(_batch())
    assert not torch.equal(copy_.norm.mean, policy.norm.mean)
    sync_module(policy, copy_)
    for (k, a), b in zip(policy.state_dict().items(), copy_.state_dict().values()):
        assert torch.equal(a, b), k
    with pytest.raises(ValueError):
        sync_module(torch.nn.Linear(2, 3), torch.nn.Linear(2, 2))


def test_resolve_device():
    from bbhgg.train.config import resolve_device

    assert resolve_device("cpu").type == "cpu"
    assert resolve_device("auto").type == ("cuda" if torch.cuda.is_available() else "cpu")
    if not torch.cuda.is_available():
        with pytest.raises(ValueError, match="no CUDA"):
            resolve_device("cuda")


@pytest.mark.cuda
def test_update_on_cuda_follows_the_cpu():
    """device=cuda: the same updates on the GPU as on the CPU (float32; fused Adam on both)."""
    cpu, gpu = _loss(), _loss().to("cuda")
    opts_cpu, opts_gpu = make_optimizers(cpu), make_optimizers(gpu)
    batch = _batch()
    for _ in range(3):
        out_cpu = ddpg_update(cpu, batch, *opts_cpu)
        out_gpu = ddpg_update(gpu, batch.to("cuda"), *opts_gpu)
    torch.testing.assert_close(out_gpu["loss_value"].cpu(), out_cpu["loss_value"], rtol=1e-3, atol=1e-5)
    for pc, pg in zip(cpu.actor_network_params.values(True, True), gpu.actor_network_params.values(True, True)):
        assert pg.device.type == "cuda"
        torch.testing.assert_close(pg.cpu(), pc, rtol=1e-3, atol=1e-5)


class _TwoCallNormalisation(HERDDPGLoss):
    """The loss as it normalised before one call did both: ``x`` and ``x'`` in two separate calls."""

    def _normalize_both(self, tensordict):
        return self.normalizer.normalize(tensordict), self.normalizer.normalize(tensordict, ("next",))


def test_update_is_bit_identical_to_the_two_call_normalisation():
    """N updates (with target updates, a changing normaliser and fresh batches) leave every parameter, target and
    optimiser state equal bit for bit to the loss that normalises ``x`` and ``x'`` in two calls."""
    from torchrl.objectives import SoftUpdate

    losses = []
    for cls in (HERDDPGLoss, _TwoCallNormalisation):
        torch.manual_seed(0)
        norm = InputNormalizer(["observation", "desired_goal"], [25, 3])
        _, actor, critic = make_actor_critic(norm, 4, hidden=64)
        losses.append((cls(actor, critic, norm, q_min=-50.0), norm))
    runs = [(loss, norm, make_optimizers(loss), SoftUpdate(loss, tau=0.05)) for loss, norm in losses]
    g = torch.Generator().manual_seed(3)
    for k in range(30):
        batch = _batch(128)
        batch["observation"] = torch.randn(128, 25, generator=g) * 3 + 1
        batch["next", "reward"] = -(torch.rand(128, 1, generator=g) < 0.7).float()
        outs = []
        for loss, norm, opts, up in runs:
            norm.update(batch)
            outs.append(ddpg_update(loss, batch, *opts))
            if k % 5 == 4:
                up.step()
        for key in outs[0].keys():
            assert torch.equal(outs[0][key], outs[1][key]), key
    (a, _, (oa1, oc1), _), (b, _, (oa2, oc2), _) = runs
    for (k, x), y in zip(a.state_dict().items(), b.state_dict().values()):
        assert torch.equal(x, y), k
    for o1, o2 in ((oa1, oa2), (oc1, oc2)):
        for s1, s2 in zip(o1.state_dict()["state"].values(), o2.state_dict()["state"].values()):
            assert all(torch.equal(s1[n], s2[n]) for n in s1)
