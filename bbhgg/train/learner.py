"""Learners: the loss, its optimisers, its target-network updates and its update counter, chosen by name.

A training loop holds one :class:`Learner` and calls :meth:`Learner.update` once per sampled batch and
:meth:`Learner.target_update` where it updates the targets (the HGG recipe: after every ``updates_per_episode``
updates); which algorithm runs is a config (:class:`LearnerConfig` ``name``), not a flag in the loop:

* ``"ddpg"`` (:class:`DDPGLearner`, the default, the paper's learner): :class:`~bbhgg.objectives.HERDDPGLoss`,
  :func:`~bbhgg.train.update.ddpg_update` (actor and critic Adam steps on every batch) and TorchRL's
  ``SoftUpdate(tau)``: exactly the updates the training recipe ran before learners existed;
* ``"td3"`` (:class:`TD3Learner`): :class:`~bbhgg.objectives.HERTD3Loss` (two critics, clipped double Q, target
  policy smoothing) with one actor step every ``policy_delay`` critic steps, and the same ``SoftUpdate(tau)``.

Either runs its forward passes in the config's ``precision`` (:class:`LearnerConfig`): float32 (the default, the
paper's), or bfloat16 autocast (the hidden layers in bfloat16, the output layers, parameters, gradients and Adam
in float32), with which a DDPG update runs about 1.5x faster on a CPU with native bf16 (an idle AMD EPYC with
``avx512_bf16``, 1 and 2 threads: ``benchmarks/learner_throughput.py``, ``bf16_update_speedup``); ``"auto"`` takes
bfloat16 only on such a CPU (:func:`bbhgg._precision.resolve_precision`).

Either may keep an exponential average of the actor (:meth:`Learner.average_actor`), updated with the targets and
used only where a run tests, checkpoints or ships a policy.

Both use the same networks, normaliser, target-Q clip and action L2 term, so HER, the energy sampler, HGG and the
penalty schedule see no difference but the learner's. :meth:`Learner.state_dict` holds the loss, both optimisers
and the counters (the TD3 actor delay resumes in phase) under the keys a run's checkpoint used before
(``"loss"``, ``"opt_actor"``, ``"opt_critic"``) plus ``"learner"``.

Examples:
    >>> from bbhgg.modules import InputNormalizer, make_actor_critic
    >>> from tensordict import TensorDict
    >>> n = InputNormalizer(["observation", "desired_goal"], [25, 3])
    >>> _, actor, critic = make_actor_critic(n, 4, hidden=32)
    >>> learner = make_learner(LearnerConfig(name="td3"), actor, critic, n, q_min=-50.0)
    >>> td = TensorDict({"observation": torch.randn(8, 25), "desired_goal": torch.randn(8, 3),
    ...                  "action": torch.rand(8, 4) * 2 - 1,
    ...                  "next": {"observation": torch.randn(8, 25), "desired_goal": torch.randn(8, 3),
    ...                           "reward": -torch.ones(8, 1), "terminated": torch.zeros(8, 1, dtype=torch.bool),
    ...                           "done": torch.zeros(8, 1, dtype=torch.bool)}}, [8])
    >>> [bool(learner.update(td)["actor_updated"]) for _ in range(4)]     # policy_delay = 2
    [False, True, False, True]
    >>> learner.target_update()
    >>> learner.state_dict()["learner"]
    {'name': 'td3', 'updates': 4, 'actor_updates': 2}
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Any, ClassVar

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import TensorDictModule
from torchrl.objectives import LossModule, SoftUpdate

from bbhgg._precision import PRECISIONS, autocast, resolve_precision
from bbhgg.modules.normalizer import InputNormalizer
from bbhgg.objectives import HERDDPGLoss, HERTD3Loss
from bbhgg.train.averaging import ActorAverage
from bbhgg.train.update import ddpg_update, make_optimizers

__all__ = ["LearnerConfig", "Learner", "DDPGLearner", "TD3Learner", "LEARNERS", "register_learner", "make_learner"]


@dataclass
class LearnerConfig:
    """Which learner and its hyper-parameters (the HGG paper's DDPG by default).

    Attributes:
        name: a key of :data:`LEARNERS` (``"ddpg"`` | ``"td3"``).
        lr_actor, lr_critic: Adam learning rates.
        tau: the soft target update's rate (``SoftUpdate(tau=...)``).
        policy_delay: TD3: critic steps per actor step (TD3's ``d``; the paper's 2).
        policy_noise: TD3: std of the target smoothing noise, in units of the action half-range (0.2).
        noise_clip: TD3: clip of that noise, in the same units (0.5).
        critics: TD3: number of critics whose min makes the target (2: clipped double Q).
        precision: the updates' forward passes: ``"float32"`` (the paper's), ``"bfloat16"`` (autocast: the
            hidden layers' products in bfloat16, see :mod:`bbhgg.modules.networks`), or ``"auto"`` (bfloat16 where
            the CPU computes it natively, float32 elsewhere and on a GPU). A start records what ``"auto"`` gave
            (``fast_dtype`` in the run's ``starts.jsonl``).

    Raises:
        ValueError: an unknown name or a value out of range.

    Examples:
        >>> LearnerConfig().name, LearnerConfig(name="td3").policy_delay
        ('ddpg', 2)
        >>> LearnerConfig(name="sac")
        Traceback (most recent call last):
        ...
        ValueError: unknown learner 'sac'; known: ddpg, td3
    """

    name: str = "ddpg"
    lr_actor: float = 1e-3
    lr_critic: float = 1e-3
    tau: float = 0.05
    policy_delay: int = 2
    policy_noise: float = 0.2
    noise_clip: float = 0.5
    critics: int = 2
    precision: str = "float32"

    def __post_init__(self) -> None:
        if self.name not in LEARNERS:
            raise ValueError(f"unknown learner {self.name!r}; known: {', '.join(LEARNERS)}")
        for k in ("lr_actor", "lr_critic"):
            v = getattr(self, k)
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"{k} must be positive, got {v}")
        if not 0.0 < self.tau <= 1.0:
            raise ValueError(f"tau must be in (0, 1], got {self.tau}")
        if int(self.policy_delay) != self.policy_delay or self.policy_delay < 1:
            raise ValueError(f"policy_delay must be an integer >= 1, got {self.policy_delay}")
        if self.policy_noise < 0 or self.noise_clip < 0:
            raise ValueError(f"policy_noise and noise_clip must be >= 0, got {self.policy_noise}, {self.noise_clip}")
        if int(self.critics) != self.critics or self.critics < 1:
            raise ValueError(f"critics must be an integer >= 1, got {self.critics}")
        if self.precision not in PRECISIONS:
            raise ValueError(f"precision must be one of {', '.join(PRECISIONS)}, got {self.precision!r}")

    def to_dict(self) -> dict:
        return asdict(self)


LEARNERS: dict[str, type[Learner]] = {}


def register_learner(name: str):
    """Class decorator: make a :class:`Learner` subclass available as ``LearnerConfig(name=name)``."""
    def deco(cls):
        if name in LEARNERS and LEARNERS[name] is not cls:
            raise ValueError(f"a learner {name!r} is already registered ({LEARNERS[name].__name__})")
        cls.name = name
        LEARNERS[name] = cls
        return cls
    return deco


class Learner:
    """A loss, its two Adam optimisers (actor, critic), its soft target update and its update counter.

    Subclasses set :meth:`make_loss` (the loss from the networks) and :meth:`update` (one step on a batch).

    Args:
        loss: the loss module (what :meth:`make_loss` builds).
        config (LearnerConfig): learning rates, ``tau`` and the learner's own settings.

    Keyword Args:
        fused (bool): fused Adam (:func:`~bbhgg.train.update.make_optimizers`). Defaults to True.
    """

    name: ClassVar[str] = ""

    def __init__(self, loss: LossModule, config: LearnerConfig, *, fused: bool = True) -> None:
        if config.name != self.name:
            raise ValueError(f"{type(self).__name__} is the {self.name!r} learner, the config names {config.name!r}")
        self.loss, self.config = loss, config
        self.opt_actor, self.opt_critic = self.make_optimizers(fused)
        self.target_updater = SoftUpdate(loss, tau=config.tau)
        self.device = next(iter(loss.parameters())).device
        self.dtype = resolve_precision(config.precision, self.device)   # the forward passes' precision
        self.updates = 0                         # update() calls so far (critic steps)
        self.average: ActorAverage | None = None   # average_actor(): an average of the actor, for the tests

    # -- to override ----------------------------------------------------------------------------------------
    @classmethod
    def make_loss(cls, config: LearnerConfig, actor: TensorDictModule, critic: TensorDictModule,
                  normalizer: InputNormalizer, *, gamma: float, action_l2: float, q_min: float | None,
                  q_max: float, bounds) -> LossModule:
        raise NotImplementedError

    def make_optimizers(self, fused: bool):
        raise NotImplementedError

    def update(self, batch: TensorDictBase) -> TensorDictBase:
        """One learning step on ``batch`` (a sampled, relabelled batch); returns detached statistics with at
        least ``loss_actor``, ``loss_value``, ``q_pi``, ``target_value`` and ``pred_value``."""
        raise NotImplementedError

    # -- shared ---------------------------------------------------------------------------------------------
    def target_update(self) -> None:
        """One soft update of every target network towards its live network (``tau``), and of the actor's
        average (:meth:`average_actor`) if there is one."""
        self.target_updater.step()
        if self.average is not None:
            self.average.update()

    def average_actor(self, actor: torch.nn.Module, horizon: float) -> ActorAverage:
        """Keep an exponential average of ``actor`` (the live actor module this learner's loss trains) over about
        ``horizon`` target updates (:class:`~bbhgg.train.averaging.ActorAverage`), updated at every
        :meth:`target_update` and held in :meth:`state_dict`; the updates themselves are unchanged."""
        self.average = ActorAverage(actor, horizon)
        return self.average

    def train_cycle(self, sample, groups: int, per_group: int, before_group=None) -> TensorDictBase | None:
        """A cycle's learning (paper Sec. V-A): ``groups`` groups of ``per_group`` :meth:`update` steps, each on a
        fresh ``sample()`` batch, with one :meth:`target_update` after each group (``before_group()``, if given,
        before each group: e.g. :meth:`~bbhgg.train.threads.IdleCoreThreads.apply`).

        Returns:
            the mean over the groups of each group's last update's statistics (None for no update).
        """
        stats = []
        for _ in range(groups if per_group > 0 else 0):
            if before_group is not None:
                before_group()
            for _ in range(per_group):
                out = self.update(sample())
            stats.append(out)
            self.target_update()
        return torch.stack(stats).mean() if stats else None

    def value(self, x: torch.Tensor) -> torch.Tensor:
        """The clipped value of normalised inputs under the live networks (HGG's V): ``loss.value``."""
        return self.loss.value(x)

    @property
    def q_range(self) -> tuple[float, float]:
        """``(q_min, q_max)``: the target-Q clip (HGG's value range)."""
        return self.loss.q_min, self.loss.q_max

    def set_learning_rates(self, lr_actor: float | None = None, lr_critic: float | None = None) -> None:
        """Change the optimisers' learning rates in place (e.g. a smaller actor rate late in training)."""
        for opt, lr in ((self.opt_actor, lr_actor), (self.opt_critic, lr_critic)):
            if lr is not None:
                if not lr > 0:
                    raise ValueError(f"a learning rate must be positive, got {lr}")
                for g in opt.param_groups:
                    g["lr"] = float(lr)

    def _counters(self) -> dict[str, Any]:
        return {"name": self.name, "updates": int(self.updates)}

    def state_dict(self) -> dict[str, Any]:
        """``{"loss", "opt_actor", "opt_critic", "learner": {"name", "updates", ...}}``: a run checkpoint's
        learner part (the first three keys as checkpoints held them before learners existed)."""
        out = {"loss": self.loss.state_dict(), "opt_actor": self.opt_actor.state_dict(),
               "opt_critic": self.opt_critic.state_dict(), "learner": self._counters()}
        if self.average is not None:
            out["actor_average"] = self.average.state_dict()
        return out

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore :meth:`state_dict`'s output. A state without ``"learner"`` (a checkpoint from before learners)
        is accepted as a DDPG one, its counter left at 0.

        Raises:
            ValueError: the state is another learner's, or lacks the actor's average this learner keeps.
        """
        meta = state.get("learner", {"name": "ddpg"})
        if meta.get("name") != self.name:
            raise ValueError(f"this is a {meta.get('name')!r} learner's state; this learner is {self.name!r}")
        if self.average is not None:
            if "actor_average" not in state:
                raise ValueError("this learner keeps an average of the actor; the state has none")
            self.average.load_state_dict(state["actor_average"])
        self.loss.load_state_dict(state["loss"])
        self.opt_actor.load_state_dict(state["opt_actor"])
        self.opt_critic.load_state_dict(state["opt_critic"])
        self.updates = int(meta.get("updates", 0))


@register_learner("ddpg")
class DDPGLearner(Learner):
    """The HGG paper's DDPG: :func:`~bbhgg.train.update.ddpg_update` on every batch (actor and critic steps),
    ``SoftUpdate(tau)`` at :meth:`target_update`, optimisers from :func:`~bbhgg.train.update.make_optimizers`.
    Bit for bit what the training recipe runs with those functions.

    Examples:
        >>> from bbhgg.modules import InputNormalizer, make_actor_critic
        >>> n = InputNormalizer(["observation"], [5])
        >>> _, actor, critic = make_actor_critic(n, 2, hidden=8)
        >>> learner = make_learner(LearnerConfig(), actor, critic, n, q_min=-50.0)
        >>> type(learner).__name__, type(learner.loss).__name__, learner.q_range
        ('DDPGLearner', 'HERDDPGLoss', (-50.0, 0.0))
    """

    @classmethod
    def make_loss(cls, config, actor, critic, normalizer, *, gamma, action_l2, q_min, q_max, bounds) -> HERDDPGLoss:
        return HERDDPGLoss(actor, critic, normalizer, gamma=gamma, action_l2=action_l2, q_min=q_min, q_max=q_max)

    def make_optimizers(self, fused: bool):
        return make_optimizers(self.loss, self.config.lr_actor, self.config.lr_critic, fused=fused)

    def update(self, batch: TensorDictBase) -> TensorDictBase:
        out = ddpg_update(self.loss, batch, self.opt_actor, self.opt_critic, dtype=self.dtype)
        self.updates += 1
        return out


@register_learner("td3")
class TD3Learner(Learner):
    """TD3: a critic step on every batch, an actor step on every ``policy_delay``-th one (the ``k``-th update
    steps the actor iff ``k % policy_delay == 0``, ``k`` counted from 1 over the whole run, so a resumed run keeps
    the phase), ``SoftUpdate(tau)`` at :meth:`target_update`.

    The statistics of a critic-only step carry the ``loss_actor`` and ``q_pi`` of the last actor step (NaN before
    the first); ``actor_updated`` says which it was. ``loss_value`` is the critics' mean loss (comparable with
    DDPG's one critic), ``loss_qvalue`` TorchRL's sum over the critics.

    Examples:
        >>> from bbhgg.modules import InputNormalizer, make_actor_critic
        >>> n = InputNormalizer(["observation"], [5])
        >>> _, actor, critic = make_actor_critic(n, 2, hidden=8)
        >>> learner = make_learner(LearnerConfig(name="td3", policy_delay=3), actor, critic, n)
        >>> type(learner.loss).__name__, learner.loss.num_qvalue_nets
        ('HERTD3Loss', 2)
    """

    def __init__(self, loss: HERTD3Loss, config: LearnerConfig, *, fused: bool = True) -> None:
        super().__init__(loss, config, fused=fused)
        self.actor_updates = 0
        self._last_actor = {"loss_actor": torch.tensor(float("nan")), "q_pi": torch.tensor(float("nan"))}

    @classmethod
    def make_loss(cls, config, actor, critic, normalizer, *, gamma, action_l2, q_min, q_max, bounds) -> HERTD3Loss:
        return HERTD3Loss(actor, critic, normalizer, num_qvalue_nets=config.critics, bounds=bounds,
                          policy_noise=config.policy_noise, noise_clip=config.noise_clip, gamma=gamma,
                          action_l2=action_l2, q_min=q_min, q_max=q_max)

    def make_optimizers(self, fused: bool):
        kw = {"fused": True} if fused else {}
        return (torch.optim.Adam(self.loss.actor_network_params.values(True, True), lr=self.config.lr_actor, **kw),
                torch.optim.Adam(self.loss.qvalue_network_params.values(True, True), lr=self.config.lr_critic, **kw))

    def update(self, batch: TensorDictBase) -> TensorDictBase:
        step_actor = (self.updates + 1) % self.config.policy_delay == 0
        with autocast(self.dtype, self.device):
            out = self.loss(batch, actor=step_actor)
        self.opt_critic.zero_grad(set_to_none=True)
        total = out["loss_qvalue"]
        if step_actor:
            self.opt_actor.zero_grad(set_to_none=True)
            total = total + out["loss_actor"]
        total.backward()
        self.opt_critic.step()
        if step_actor:
            self.opt_actor.step()
            self.actor_updates += 1
            self._last_actor = {"loss_actor": out["loss_actor"].detach(), "q_pi": out["q_pi"]}
        self.updates += 1
        n = self.loss.num_qvalue_nets
        return TensorDict({**self._last_actor, "loss_value": out["loss_qvalue"].detach() / n,
                           "loss_qvalue": out["loss_qvalue"].detach(), "pred_value": out["pred_value"],
                           "target_value": out["target_value"],
                           "actor_updated": torch.tensor(float(step_actor))}, batch_size=[])

    def _counters(self) -> dict[str, Any]:
        return {**super()._counters(), "actor_updates": int(self.actor_updates)}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        super().load_state_dict(state)
        self.actor_updates = int(state["learner"].get("actor_updates", self.updates // self.config.policy_delay))


def make_learner(config: LearnerConfig, actor: TensorDictModule, critic: TensorDictModule,
                 normalizer: InputNormalizer, *, gamma: float = 0.98, action_l2: float = 1.0,
                 q_min: float | None = None, q_max: float = 0.0, bounds=(-1.0, 1.0), fused: bool = True) -> Learner:
    """The learner ``config.name`` on these networks (:func:`bbhgg.modules.make_actor_critic`'s ``actor`` and
    ``critic``) and the shared normaliser.

    Args:
        config: the learner's config.
        actor: the actor network.
        critic: the critic network.
        normalizer: the input normaliser both share.

    Keyword Args:
        gamma (float): discount. Defaults to 0.98.
        action_l2 (float): the action L2 term's weight. Defaults to 1.
        q_min (float, optional): lower target-Q clip (None: ``-1 / (1 - gamma)``; the recipe passes
            ``min(final eta, -1) / (1 - gamma)``).
        q_max (float): upper target-Q clip. Defaults to 0.
        bounds: the action bounds (TD3's smoothing noise scale and clip). Defaults to ``(-1, 1)``.
        fused (bool): fused Adam. Defaults to True.

    Note:
        TD3 stacks the critics' parameters into ``loss.qvalue_network_params``: the ``critic`` module passed in is
        then not the live critic (read Q through ``loss.q_values``), unlike DDPG's.
    """
    cls = LEARNERS[config.name]
    loss = cls.make_loss(config, actor, critic, normalizer, gamma=gamma, action_l2=action_l2, q_min=q_min,
                         q_max=q_max, bounds=bounds)
    return cls(loss, config, fused=fused)


class CriticValue:
    """HGG's value function ``V(s_0, g)`` from a critic loss: ``loss.value(normalizer.normalize(td))`` (paper
    Sec. III-C, the value term of the matching cost), computed on ``device`` and handed back on the CPU.

    A small callable object for :class:`~bbhgg.hgg.HGGSampler`'s ``value_fn``, built from the learner's loss once
    the learner exists (no closure over a name bound later).

    Args:
        loss: a loss with a ``value`` module (:class:`~bbhgg.objectives.DDPGLoss`'s ``value``: the critic at the
            actor's action), ``TensorDict [B] -> [B, 1]``.
        normalizer: the input normaliser (``normalize(td) -> td``).
        device: where ``loss`` lives. Defaults to the CPU.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> class Loss:
        ...     def value(self, td):
        ...         return td["x"].sum(-1, keepdim=True)
        >>> class Identity:
        ...     def normalize(self, td):
        ...         return td
        >>> CriticValue(Loss(), Identity())(TensorDict({"x": torch.ones(3, 2)}, [3]))
        tensor([2., 2., 2.])
    """

    def __init__(self, loss, normalizer, device: torch.device | str = "cpu") -> None:
        self.loss, self.normalizer, self.device = loss, normalizer, torch.device(device)

    def __call__(self, td):
        return self.loss.value(self.normalizer.normalize(td.to(self.device))).squeeze(-1).cpu()
