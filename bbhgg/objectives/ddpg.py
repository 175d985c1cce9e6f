"""DDPG as HER/HGG run it (docs/design.md, "Learner"), as a :class:`torchrl.objectives.DDPGLoss`."""
from __future__ import annotations

from copy import deepcopy

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import TensorDictModule
from torchrl.objectives import DDPGLoss, ValueEstimators

from bbhgg.modules.normalizer import InputNormalizer

__all__ = ["HERDDPGLoss", "set_her_terms"]


def set_her_terms(loss: torch.nn.Module, normalizer: InputNormalizer, *, gamma: float, action_l2: float,
                  q_min: float | None, q_max: float) -> None:
    """Give a loss HER's terms: the shared normaliser, ``gamma``, the action L2 weight and the target-Q clip
    ``[q_min, q_max]`` (``q_min`` None: ``-1 / (1 - gamma)``), shared by :class:`HERDDPGLoss` and
    :class:`~bbhgg.objectives.HERTD3Loss`.

    Raises:
        ValueError: ``q_min >= q_max``.

    Examples:
        >>> m = torch.nn.Module()
        >>> set_her_terms(m, None, gamma=0.98, action_l2=1.0, q_min=None, q_max=0.0)
        >>> round(m.q_min, 6), m.q_max
        (-50.0, 0.0)
    """
    loss.normalizer = normalizer
    loss.gamma = float(gamma)
    loss.action_l2 = float(action_l2)
    loss.q_min = -1.0 / (1.0 - gamma) if q_min is None else float(q_min)
    loss.q_max = float(q_max)
    if loss.q_min >= loss.q_max:
        raise ValueError(f"q_min ({loss.q_min}) must be below q_max ({loss.q_max})")


class HERDDPGLoss(DDPGLoss):
    """DDPG with target actor and critic, the target-Q clip and the action L2 term of HER.

    * critic: ``L_Q = mean (Q(x, a) - y)^2`` with ``y = r + gamma (1 - terminated) clip(Q'(x', pi'(x')), q_min, q_max)``
      (``Q'``, ``pi'`` the target networks; ``q_min = min(eta, -1) / (1 - gamma)``, ``q_max = 0``);
    * actor: ``L_pi = -mean Q(x, pi(x)) + action_l2 * mean pi(x)^2`` through the critic with its parameters
      held fixed (the critic gets no gradient from the actor loss);
    * ``x = normalizer(observation || goal || ...)`` of the sampled (relabelled) batch, ``x'`` of its
      ``"next"`` entries, normalised with the same running statistics.

    It is a :class:`~torchrl.objectives.DDPGLoss` (``delay_actor=True, delay_value=True``): its parameters,
    target parameters, ``SoftUpdate``, ``state_dict`` and keys are TorchRL's. The forward pass calls the actor
    and critic ``nn.Module``s directly, with the target modules bound once to the target parameters, instead of
    swapping parameters in and out of the modules on every call: that is what makes TorchRL's stock loss about
    25 % slower than plain torch for these small networks.

    Args:
        actor (TensorDictModule): reads the normalised input, writes ``"action"`` (see
            :func:`bbhgg.modules.make_actor_critic`).
        critic (TensorDictModule): reads the normalised input and ``"action"``.
        normalizer (InputNormalizer): the shared input normaliser.

    Keyword Args:
        gamma (float): discount. Defaults to 0.98.
        action_l2 (float): weight of the action L2 term. Defaults to 1.0.
        q_min (float, optional): lower target-Q clip. Defaults to ``-1 / (1 - gamma)``.
        q_max (float): upper target-Q clip. Defaults to 0.

    Examples:
        >>> from bbhgg.modules import InputNormalizer, make_actor_critic
        >>> n = InputNormalizer(["observation", "desired_goal"], [25, 3])
        >>> policy, actor, critic = make_actor_critic(n, 4)
        >>> loss = HERDDPGLoss(actor, critic, n)
        >>> td = TensorDict({"observation": torch.randn(8, 25), "desired_goal": torch.randn(8, 3),
        ...                  "action": torch.rand(8, 4) * 2 - 1,
        ...                  "next": {"observation": torch.randn(8, 25), "desired_goal": torch.randn(8, 3),
        ...                           "reward": -torch.ones(8, 1), "terminated": torch.zeros(8, 1, dtype=torch.bool),
        ...                           "done": torch.zeros(8, 1, dtype=torch.bool)}}, [8])
        >>> out = loss(td)
        >>> sorted(out.keys())
        ['loss_actor', 'loss_value', 'pred_value', 'q_pi', 'target_value']
    """

    def __init__(self, actor: TensorDictModule, critic: TensorDictModule, normalizer: InputNormalizer, *,
                 gamma: float = 0.98, action_l2: float = 1.0, q_min: float | None = None, q_max: float = 0.0) -> None:
        super().__init__(actor, critic, delay_actor=True, delay_value=True)
        self.make_value_estimator(ValueEstimators.TD0, gamma=gamma)
        set_her_terms(self, normalizer, gamma=gamma, action_l2=action_l2, q_min=q_min, q_max=q_max)
        # plain modules: the live ones share their Parameter objects with actor/value_network_params
        self.__dict__["_actor"] = actor.module
        self.__dict__["_critic"] = critic.module
        self.__dict__["_target_actor"] = self._bind(actor, self.target_actor_network_params)
        self.__dict__["_target_critic"] = self._bind(critic, self.target_value_network_params)
        self._critic_params = list(critic.module.parameters())

    @staticmethod
    def _bind(module: TensorDictModule, params: TensorDictBase) -> torch.nn.Module:
        """A copy of ``module.module`` whose tensors *are* ``params`` (kept in sync by SoftUpdate's in-place ops)."""
        copy = deepcopy(module.module)
        params["module"].to_module(copy)
        return copy

    def _normalize_both(self, tensordict: TensorDictBase) -> tuple[torch.Tensor, torch.Tensor]:
        """``x`` and ``x'`` normalised in one call (elementwise: the same numbers as two calls)."""
        if not tensordict.batch_dims:
            return self.normalizer.normalize(tensordict), self.normalizer.normalize(tensordict, ("next",))
        cat = self.normalizer.cat
        both = self.normalizer.norm(torch.cat([cat(tensordict), cat(tensordict, ("next",))], 0))
        n = tensordict.batch_size[0]
        return both[:n], both[n:]

    def value(self, x: torch.Tensor) -> torch.Tensor:
        """``clip(Q(x, pi(x)), q_min, q_max)`` of the live networks on normalised inputs (HGG's V)."""
        return self._critic(x, self._actor(x)).clamp(self.q_min, self.q_max)

    def forward(self, tensordict: TensorDictBase) -> TensorDict:
        keys = self.tensor_keys
        x, x_next = self._normalize_both(tensordict)
        action = tensordict["action"]
        reward = tensordict["next", keys.reward]
        not_term = 1.0 - tensordict["next", keys.terminated].to(reward.dtype)
        with torch.no_grad():
            q_next = self._target_critic(x_next, self._target_actor(x_next)).clamp(self.q_min, self.q_max)
            target = reward + self.gamma * not_term * q_next
        q = self._critic(x, action)
        loss_value = (q - target).pow(2).mean()
        for p in self._critic_params:
            p.requires_grad_(False)
        try:
            pi = self._actor(x)
            q_pi = self._critic(x, pi)
        finally:
            for p in self._critic_params:
                p.requires_grad_(True)
        loss_actor = -q_pi.mean() + self.action_l2 * pi.pow(2).mean()
        return TensorDict({
            "loss_actor": loss_actor, "loss_value": loss_value, "pred_value": q.detach().mean(),
            "target_value": target.mean(), "q_pi": q_pi.detach().mean(),
        }, batch_size=[])
