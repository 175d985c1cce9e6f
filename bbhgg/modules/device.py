"""A policy that computes on one device (e.g. the learner's GPU) and acts in envs on another (the CPU).

The training envs (MuJoCo, the renderer) and the replay live on the CPU; with ``device=cuda`` the learner's
actor and normaliser live on the GPU. :class:`PolicyOnDevice` lets the envs act with the learner's own modules
(no CPU copy to keep in sync): it moves the policy's inputs to the modules' device and writes its outputs back on
the tensordict's device, so exploration noise, the env and the replay see CPU tensors as before.
"""
from __future__ import annotations

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase

__all__ = ["PolicyOnDevice"]


class PolicyOnDevice(TensorDictModuleBase):
    """Runs ``policy`` on ``device`` for tensordicts on any device.

    Reads ``policy.in_keys`` from the tensordict, moves them to ``device``, runs ``policy`` there and writes
    ``policy.out_keys`` back into the tensordict on its device (the CPU when it has none). The wrapped module is
    not copied: it is the learner's, so the acting policy follows every update. ``state_dict`` and
    ``load_state_dict`` are the wrapped module's (same keys), so weights saved from either load into the other.

    Args:
        policy: a TensorDict module (e.g. :func:`~bbhgg.modules.make_actor_critic`'s ``policy``), already on
            ``device``.
        device: where ``policy`` computes. Defaults to the device of its first parameter.

    Examples:
        >>> from tensordict import TensorDict
        >>> from bbhgg.modules import InputNormalizer, make_actor_critic
        >>> policy, _, _ = make_actor_critic(InputNormalizer(["observation", "desired_goal"], [25, 3]), 4)
        >>> acting = PolicyOnDevice(policy, "cpu")      # "cuda" with the policy on the GPU
        >>> td = acting(TensorDict({"observation": torch.zeros(2, 25), "desired_goal": torch.zeros(2, 3)}, [2]))
        >>> td["action"].device, td["action"].shape
        (device(type='cpu'), torch.Size([2, 4]))
    """

    def __init__(self, policy: TensorDictModuleBase, device: torch.device | str | None = None) -> None:
        super().__init__()
        if device is None:
            p = next(iter(policy.parameters()), None)
            device = p.device if p is not None else torch.device("cpu")
        self.device = torch.device(device)
        self.policy = policy
        self.in_keys = list(policy.in_keys)
        self.out_keys = list(policy.out_keys)

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        dest = tensordict.device if tensordict.device is not None else torch.device("cpu")
        if dest == self.device:
            return self.policy(tensordict)
        inputs = tensordict.select(*self.in_keys).to(self.device, non_blocking=True)
        out = self.policy(inputs)
        for key in self.out_keys:
            tensordict.set(key, out.get(key).to(dest))
        return tensordict

    def state_dict(self, *args, **kwargs):
        """The wrapped policy's ``state_dict`` (its keys, no prefix)."""
        return self.policy.state_dict(*args, **kwargs)

    def load_state_dict(self, state_dict, *args, **kwargs):
        """Loads into the wrapped policy (its keys, no prefix)."""
        return self.policy.load_state_dict(state_dict, *args, **kwargs)

    def __repr__(self) -> str:
        return f"{type(self).__name__}(device={self.device}, policy={type(self.policy).__name__})"
