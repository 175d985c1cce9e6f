"""One DDPG update step, shared by the training recipe and the learner benchmark."""
from __future__ import annotations

import torch
from tensordict import TensorDictBase

from bbhgg.objectives import HERDDPGLoss

__all__ = ["ddpg_update", "make_optimizers"]


def make_optimizers(loss: HERDDPGLoss, lr_actor: float = 1e-3, lr_critic: float = 1e-3):
    """Adam on the actor's and on the critic's parameters (SPEC §5)."""
    return (torch.optim.Adam(loss.actor_network_params.values(True, True), lr=lr_actor),
            torch.optim.Adam(loss.value_network_params.values(True, True), lr=lr_critic))


def ddpg_update(loss: HERDDPGLoss, batch: TensorDictBase, opt_actor: torch.optim.Optimizer,
                opt_critic: torch.optim.Optimizer) -> TensorDictBase:
    """Critic and actor Adam steps on one batch (one backward: the actor loss gives the critic no gradient).

    Returns:
        The detached loss outputs.
    """
    out = loss(batch)
    opt_actor.zero_grad(set_to_none=True)
    opt_critic.zero_grad(set_to_none=True)
    (out["loss_actor"] + out["loss_value"]).backward()
    opt_actor.step()
    opt_critic.step()
    return out.detach()
