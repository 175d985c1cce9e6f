"""TD3 with HER's target-Q clip and action L2 term, as a :class:`torchrl.objectives.TD3Loss`."""
from __future__ import annotations

from copy import deepcopy

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import TensorDictModule
from torch import nn
from torch.func import functional_call, vmap
from torchrl.objectives import TD3Loss, ValueEstimators

from bbhgg.modules.networks import GoalCritic
from bbhgg.modules.normalizer import InputNormalizer
from bbhgg.objectives.ddpg import set_her_terms

__all__ = ["HERTD3Loss", "independent_critics"]


def independent_critics(critic: TensorDictModule, n: int = 2) -> list[TensorDictModule]:
    """``critic`` and ``n - 1`` copies of it with fresh weights, initialised as
    :func:`bbhgg.modules.make_actor_critic` initialises its networks (Glorot-uniform kernels, zero biases).

    TD3's clipped double Q needs critics that differ: two copies of one network fed the same batches stay equal,
    and the min of two equal estimates is no correction. TorchRL's ``TD3Loss`` given a single critic resamples
    every weight uniformly between its min and max; this keeps the builder's initialisation instead.

    Examples:
        >>> from bbhgg.modules import InputNormalizer, make_actor_critic
        >>> _, _, critic = make_actor_critic(InputNormalizer(["observation"], [5]), 2, hidden=8)
        >>> a, b = independent_critics(critic)
        >>> a is critic, torch.equal(a.module.net[0].weight, b.module.net[0].weight)
        (True, False)
        >>> float(b.module.net[0].bias.detach().abs().sum())
        0.0
    """
    if n < 1:
        raise ValueError(f"n must be >= 1, got {n}")
    out = [critic]
    for _ in range(n - 1):
        copy = deepcopy(critic)
        for m in copy.modules():
            if isinstance(m, nn.Linear):
                nn.init.xavier_uniform_(m.weight)
                nn.init.zeros_(m.bias)
        out.append(copy)
    return out


def _stacked_mlp(module: nn.Module) -> list | None:
    """The layers of a :class:`GoalCritic` (``Linear`` / ``ReLU`` only) as ``("linear", name) / ("relu", None)``
    steps for the batched-matmul forward; None for any other critic (then the generic ``vmap`` path runs)."""
    if type(module) is not GoalCritic or not isinstance(module.net, nn.Sequential):
        return None
    steps = []
    for i, m in enumerate(module.net):
        if type(m) is nn.Linear and m.bias is not None:
            steps.append(("linear", f"net.{i}"))
        elif type(m) is nn.ReLU:
            steps.append(("relu", None))
        else:
            return None
    return steps


class HERTD3Loss(TD3Loss):
    """TD3 (Fujimoto et al. 2018) with the target networks, the target-Q clip and the action L2 term of HER.

    With ``n`` critics ``Q_1..Q_n`` (``n = 2``: TD3's clipped double Q), target actor ``pi'`` and target
    critics ``Q_i'``:

    * target policy smoothing: ``a' = clip(pi'(x') + clip(N(0, sigma^2), -c, c), low, high)`` with
      ``sigma = policy_noise * h``, ``c = noise_clip * h`` and ``h = (high - low) / 2`` the action half-range
      (per dimension);
    * critics: ``L_Q = sum_i mean (Q_i(x, a) - y)^2`` with
      ``y = r + gamma (1 - terminated) clip(min_i Q_i'(x', a'), q_min, q_max)`` (TorchRL's sum over the critics);
    * actor: ``L_pi = -mean Q_1(x, pi(x)) + action_l2 * mean pi(x)^2`` through ``Q_1`` with the critics'
      parameters detached, as TD3 and TorchRL do; the actor's update is delayed by the learner
      (:class:`bbhgg.train.learner.TD3Learner`: one actor step every ``policy_delay`` critic steps);
    * ``x = normalizer(observation || goal || ...)`` of the sampled (relabelled) batch, ``x'`` of its ``"next"``
      entries, with the same running statistics, as :class:`~bbhgg.objectives.HERDDPGLoss` does.

    It is a :class:`~torchrl.objectives.TD3Loss` (``delay_actor=True, delay_qvalue=True``, ``loss_function="l2"``,
    a TD(0) value estimator): parameters (the critics' stacked along a leading dim of size ``n``), target
    parameters, ``SoftUpdate``, ``state_dict`` and keys are TorchRL's, and TorchRL's own ``actor_loss`` /
    ``value_loss`` still work on inputs carrying ``"policy_input"`` (without the clip and the L2 term). The
    forward pass calls the networks directly (a batched matmul over the stacked critic weights for
    :class:`~bbhgg.modules.GoalCritic`, ``torch.func.vmap`` otherwise), as HERDDPGLoss does for speed.

    Args:
        actor (TensorDictModule): reads the normalised input, writes ``"action"`` (see
            :func:`bbhgg.modules.make_actor_critic`).
        critic (TensorDictModule or list): one critic (``num_qvalue_nets - 1`` independently initialised copies
            are added, :func:`independent_critics`) or the list of critics.
        normalizer (InputNormalizer): the shared input normaliser.

    Keyword Args:
        num_qvalue_nets (int): critics when ``critic`` is one module. Defaults to 2.
        bounds (tuple): the action bounds ``(low, high)`` (floats or tensors). Defaults to ``(-1.0, 1.0)``.
        policy_noise (float): std of the target smoothing noise, in units of the action half-range.
            Defaults to 0.2.
        noise_clip (float): clip of that noise, in units of the action half-range. Defaults to 0.5.
        gamma (float): discount. Defaults to 0.98.
        action_l2 (float): weight of the action L2 term. Defaults to 1.0.
        q_min (float, optional): lower target-Q clip. Defaults to ``-1 / (1 - gamma)``.
        q_max (float): upper target-Q clip. Defaults to 0.

    Examples:
        >>> from bbhgg.modules import InputNormalizer, make_actor_critic
        >>> n = InputNormalizer(["observation", "desired_goal"], [25, 3])
        >>> policy, actor, critic = make_actor_critic(n, 4, hidden=32)
        >>> loss = HERTD3Loss(actor, critic, n)
        >>> td = TensorDict({"observation": torch.randn(8, 25), "desired_goal": torch.randn(8, 3),
        ...                  "action": torch.rand(8, 4) * 2 - 1,
        ...                  "next": {"observation": torch.randn(8, 25), "desired_goal": torch.randn(8, 3),
        ...                           "reward": -torch.ones(8, 1), "terminated": torch.zeros(8, 1, dtype=torch.bool),
        ...                           "done": torch.zeros(8, 1, dtype=torch.bool)}}, [8])
        >>> out = loss(td)
        >>> sorted(out.keys())
        ['loss_actor', 'loss_qvalue', 'pred_value', 'q_pi', 'target_value']
        >>> loss.qvalue_network_params["module", "net", "0", "weight"].shape    # two critics, stacked
        torch.Size([2, 32, 32])
        >>> sorted(loss(td, actor=False).keys())                                 # a critic-only step
        ['loss_qvalue', 'pred_value', 'target_value']
    """

    def __init__(self, actor: TensorDictModule, critic: TensorDictModule | list[TensorDictModule],
                 normalizer: InputNormalizer, *, num_qvalue_nets: int = 2, bounds=(-1.0, 1.0),
                 policy_noise: float = 0.2, noise_clip: float = 0.5, gamma: float = 0.98, action_l2: float = 1.0,
                 q_min: float | None = None, q_max: float = 0.0) -> None:
        critics = list(critic) if isinstance(critic, (list, tuple)) else independent_critics(critic, num_qvalue_nets)
        if len(critics) < 1:
            raise ValueError("at least one critic is needed")
        if policy_noise < 0 or noise_clip < 0:
            raise ValueError(f"policy_noise and noise_clip must be >= 0, got {policy_noise}, {noise_clip}")
        super().__init__(actor, critics, bounds=bounds, num_qvalue_nets=len(critics), policy_noise=policy_noise,
                         noise_clip=noise_clip, loss_function="l2", delay_actor=True, delay_qvalue=True)
        self.make_value_estimator(ValueEstimators.TD0, gamma=gamma)
        half = (self.max_action - self.min_action) / 2
        del self.policy_noise, self.noise_clip       # TorchRL's floats -> absolute per-dimension buffers
        self.register_buffer("policy_noise", float(policy_noise) * half)
        self.register_buffer("noise_clip", float(noise_clip) * half)
        self.relative_policy_noise, self.relative_noise_clip = float(policy_noise), float(noise_clip)
        set_her_terms(self, normalizer, gamma=gamma, action_l2=action_l2, q_min=q_min, q_max=q_max)
        # plain modules: the live actor shares its Parameters with actor_network_params; the target actor is a
        # copy bound to the target parameters (kept in sync by SoftUpdate's in-place ops)
        self.__dict__["_actor"] = actor.module
        target_actor = deepcopy(actor.module)
        self.target_actor_network_params["module"].to_module(target_actor)
        self.__dict__["_target_actor"] = target_actor
        self.__dict__["_critic_base"] = deepcopy(critics[0].module)      # the structure the stacked weights fill
        self._steps = _stacked_mlp(self._critic_base)

    # -- the critics, all at once ---------------------------------------------------------------------------
    def q_values(self, x: torch.Tensor, action: torch.Tensor, params: TensorDictBase | None = None) -> torch.Tensor:
        """``[n, B, 1]``: every critic's ``Q_i(x, action)`` on normalised inputs ``x`` (``params``: the stacked
        critic parameters to use; defaults to the live ones)."""
        params = (self.qvalue_network_params if params is None else params)["module"]
        if self._steps is not None:                  # GoalCritic: one batched matmul per layer
            h = torch.cat([x, action], -1).expand(params.batch_size[0], *x.shape[:-1], -1)
            for i, (kind, name) in enumerate(self._steps):
                if kind == "relu":
                    h = torch.relu(h)
                    continue
                w, b = params[tuple(name.split("."))]["weight"], params[tuple(name.split("."))]["bias"]
                if i == len(self._steps) - 1 and torch.is_autocast_enabled(h.device.type):
                    with torch.autocast(h.device.type, enabled=False):   # the output layer in fp32, as GoalCritic's
                        h = torch.baddbmm(b.unsqueeze(1), h.float(), w.transpose(1, 2))
                else:
                    h = torch.baddbmm(b.unsqueeze(1), h, w.transpose(1, 2))
            return h
        flat = dict(params.flatten_keys(".").items())
        return vmap(lambda p: functional_call(self._critic_base, p, (x, action)))(flat)

    def value(self, x: torch.Tensor) -> torch.Tensor:
        """``clip(min_i Q_i(x, pi(x)), q_min, q_max)`` of the live networks on normalised inputs (HGG's V): the
        critics' pessimistic estimate, the one the targets use."""
        return self.q_values(x, self._actor(x)).min(0).values.clamp(self.q_min, self.q_max)

    def smoothed_target_action(self, x_next: torch.Tensor) -> torch.Tensor:
        """``clip(pi'(x') + clip(N(0, sigma^2), -c, c), low, high)``: the target policy's smoothed action."""
        a = self._target_actor(x_next)
        noise = torch.max(torch.min(torch.randn_like(a) * self.policy_noise, self.noise_clip), -self.noise_clip)
        return torch.max(torch.min(a + noise, self.max_action), self.min_action)

    def forward(self, tensordict: TensorDictBase, *, actor: bool = True) -> TensorDict:
        """The critic loss and (with ``actor=True``) the actor loss of a batch; ``actor=False`` skips the actor's
        forward pass (TD3's critic-only steps)."""
        keys = self.tensor_keys
        x = self.normalizer.normalize(tensordict)
        x_next = self.normalizer.normalize(tensordict, ("next",))
        reward = tensordict["next", keys.reward]
        not_term = 1.0 - tensordict["next", keys.terminated].to(reward.dtype)
        with torch.no_grad():
            a_next = self.smoothed_target_action(x_next)
            q_next = self.q_values(x_next, a_next, self.target_qvalue_network_params).min(0).values
            target = reward + self.gamma * not_term * q_next.clamp(self.q_min, self.q_max)
        q = self.q_values(x, tensordict[keys.action])                      # [n, B, 1]
        loss_qvalue = (q - target).pow(2).mean((1, 2)).sum()
        out = {"loss_qvalue": loss_qvalue, "pred_value": q.detach().mean(), "target_value": target.mean()}
        if actor:
            pi = self._actor(x)
            # only Q_1 is needed: the first critic's slice of the stacked (detached) weights, not all n critics
            q_pi = self.q_values(x, pi, self._cached_detach_qvalue_network_params[:1])[0]
            out["loss_actor"] = -q_pi.mean() + self.action_l2 * pi.pow(2).mean()
            out["q_pi"] = q_pi.detach().mean()
        return TensorDict(out, batch_size=[])
