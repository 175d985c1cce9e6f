"""One DDPG update step, shared by the training recipe and the learner benchmark."""
from __future__ import annotations

import torch
from tensordict import TensorDictBase

from bbhgg._precision import autocast
from bbhgg.objectives import HERDDPGLoss

__all__ = ["ddpg_update", "make_optimizers", "sync_module", "update_normalizer"]


def sync_module(src: torch.nn.Module, dst: torch.nn.Module) -> torch.nn.Module:
    """Copy ``src``'s parameters and buffers into ``dst`` in place (any devices), e.g. the learner's policy on
    CUDA into the CPU copy that acts in the envs. Returns ``dst``.

    Examples:
        >>> a, b = torch.nn.Linear(2, 2), torch.nn.Linear(2, 2)
        >>> torch.equal(sync_module(a, b).weight, a.weight)
        True
    """
    with torch.no_grad():
        for (name, s), (_, d) in zip(src.state_dict(keep_vars=True).items(), dst.state_dict(keep_vars=True).items()):
            if s.shape != d.shape:
                raise ValueError(f"{name}: {tuple(s.shape)} vs {tuple(d.shape)}")
            d.copy_(s)
    return dst


def update_normalizer(normalizer, sample, n: int) -> None:
    """The authors' normaliser update after storing a cycle: ``n`` HER batches (``sample()``; one per stored
    episode), each seen with its inputs and its ``"next"`` inputs.

    Examples:
        >>> from tensordict import TensorDict
        >>> from bbhgg.modules import InputNormalizer
        >>> norm = InputNormalizer(["observation"], [2])
        >>> batch = TensorDict({"observation": torch.ones(4, 2), ("next", "observation"): torch.ones(4, 2)}, [4])
        >>> update_normalizer(norm, lambda: batch, 3)
        >>> int(norm.norm.count)
        24
    """
    for _ in range(n):
        batch = sample()
        normalizer.update(batch)
        normalizer.update(batch, ("next",))


def make_optimizers(loss: HERDDPGLoss, lr_actor: float = 1e-3, lr_critic: float = 1e-3, fused: bool = True):
    """Adam on the actor's and on the critic's parameters (docs/design.md, "Learner").

    ``fused=True`` uses torch's fused Adam kernel (same maths, one kernel for all tensors): on this project's
    2-core CPU it halves the optimiser's share of a DDPG update (0.94 -> 0.42 ms for both steps in a probe).
    """
    kw = {"fused": True} if fused else {}
    return (torch.optim.Adam(loss.actor_network_params.values(True, True), lr=lr_actor, **kw),
            torch.optim.Adam(loss.value_network_params.values(True, True), lr=lr_critic, **kw))


def ddpg_update(loss: HERDDPGLoss, batch: TensorDictBase, opt_actor: torch.optim.Optimizer,
                opt_critic: torch.optim.Optimizer, *, dtype: torch.dtype = torch.float32) -> TensorDictBase:
    """Critic and actor Adam steps on one batch (one backward: the actor loss gives the critic no gradient).

    Args:
        dtype: the forward's precision: ``torch.float32`` (the plain update), or ``torch.bfloat16`` (the forward
            under bfloat16 autocast, :func:`bbhgg._precision.autocast`: the hidden layers' products in bfloat16,
            the parameters, their gradients and the optimiser's state in float32).

    Returns:
        The detached loss outputs.
    """
    with autocast(dtype, batch.device if batch.device is not None else "cpu"):
        out = loss(batch)
    opt_actor.zero_grad(set_to_none=True)
    opt_critic.zero_grad(set_to_none=True)
    (out["loss_actor"] + out["loss_value"]).backward()
    opt_actor.step()
    opt_critic.step()
    return out.detach()
