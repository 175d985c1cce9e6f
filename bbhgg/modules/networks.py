"""Actor and critic of goal-conditioned DDPG: 3 x 256 ReLU MLPs on the normalised input (docs/design.md, "Learner").

Under bfloat16 autocast (a learner whose ``precision`` is bfloat16, :mod:`bbhgg._precision`) the hidden layers run
in bfloat16 and the output layer in float32 on the hidden features cast back: an action or a Q-value rounded to
bfloat16's 8 bits would be off by up to 0.06 at Q = -10, a large share of the one-step differences the critic
learns, while the hidden features' rounding averages out in the output layer's sum. Without autocast the forward
is the plain float32 one, bit for bit.
"""
from __future__ import annotations

import torch
from tensordict.nn import TensorDictModule, TensorDictSequential
from torch import nn

from bbhgg.modules.normalizer import InputNormalizer

__all__ = ["GoalActor", "GoalCritic", "make_actor_critic"]


def _mlp(inp: int, out: int, hidden: int, depth: int) -> nn.Sequential:
    layers, w = [], inp
    for _ in range(depth):
        layers += [nn.Linear(w, hidden), nn.ReLU()]
        w = hidden
    layers.append(nn.Linear(w, out))
    for m in layers:
        if isinstance(m, nn.Linear):  # Glorot-uniform kernels, zero biases, as the original
            nn.init.xavier_uniform_(m.weight)
            nn.init.zeros_(m.bias)
    return nn.Sequential(*layers)


def _forward(net: nn.Sequential, x: torch.Tensor) -> torch.Tensor:
    """``net(x)`` (``Sequential.forward``'s loop); under autocast, the last layer in float32 (see the module
    docstring)."""
    last = len(net) - 1
    for i, layer in enumerate(net):
        if i == last and torch.is_autocast_enabled(x.device.type):
            with torch.autocast(x.device.type, enabled=False):
                return layer(x.float())
        x = layer(x)
    return x


class GoalActor(nn.Module):
    """``tanh(MLP(x))`` on the normalised input ``x``; the output is the action in [-1, 1]."""

    def __init__(self, in_features: int, action_dim: int, *, hidden: int = 256, depth: int = 3) -> None:
        super().__init__()
        self.net = _mlp(in_features, action_dim, hidden, depth)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return torch.tanh(_forward(self.net, x))


class GoalCritic(nn.Module):
    """``Q(x, a) = MLP(x || a)`` on the normalised input ``x`` and the action."""

    def __init__(self, in_features: int, action_dim: int, *, hidden: int = 256, depth: int = 3) -> None:
        super().__init__()
        self.net = _mlp(in_features + action_dim, 1, hidden, depth)

    def forward(self, x: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        return _forward(self.net, torch.cat([x, action], -1))


def make_actor_critic(normalizer: InputNormalizer, action_dim: int, *, hidden: int = 256, depth: int = 3):
    """Build the TensorDict modules: the policy (normaliser -> actor), the actor and the critic.

    Returns:
        ``(policy, actor, critic)``: ``policy`` reads the raw ``normalizer.in_keys`` and writes ``"action"``;
        ``actor`` reads ``"policy_input"``; ``critic`` reads ``"policy_input"`` and ``"action"`` and writes
        ``"state_action_value"``.

    Examples:
        >>> n = InputNormalizer(["observation", "desired_goal"], [25, 3])
        >>> policy, actor, critic = make_actor_critic(n, 4)
        >>> from tensordict import TensorDict
        >>> td = policy(TensorDict({"observation": torch.zeros(2, 25), "desired_goal": torch.zeros(2, 3)}, [2]))
        >>> critic(td)["state_action_value"].shape
        torch.Size([2, 1])
    """
    key = normalizer.out_keys[0]
    actor = TensorDictModule(GoalActor(normalizer.size, action_dim, hidden=hidden, depth=depth),
                             in_keys=[key], out_keys=["action"])
    critic = TensorDictModule(GoalCritic(normalizer.size, action_dim, hidden=hidden, depth=depth),
                              in_keys=[key, "action"], out_keys=["state_action_value"])
    policy = TensorDictSequential(normalizer, actor)
    return policy, actor, critic
