"""An exponential average of the actor, tested and checkpointed beside the live actor: :class:`ActorAverage`.

Late in training the per-cycle tests of a run swing by 0.1-0.2 between tests two cycles apart, and the final
policy loses part of the best checkpoint's success (docs/learner-ab.md). Collection and the updates use the
live actor; an average of the actor over the last few cycles, kept only to be tested, checkpointed and shipped,
smooths what is shipped without changing what is learned (Polyak averaging; the critic's target actor is such an
average, over less than half a cycle).

:class:`ActorAverage` wraps :class:`torch.optim.swa_utils.AveragedModel` with
:func:`~torch.optim.swa_utils.get_ema_multi_avg_fn`: one update per group of updates (where the targets get their
soft update), ``decay = 1 - 1 / horizon`` with the horizon in groups (a training run passes ``average_cycles x
episodes``), so the average's weights on past actors fall by ``1/e`` over about ``horizon`` updates. Its first update
copies the actor.

Examples:
    >>> import torch
    >>> from bbhgg.modules import InputNormalizer, make_actor_critic
    >>> n = InputNormalizer(["observation"], [4])
    >>> policy, actor, _ = make_actor_critic(n, 2, hidden=8)
    >>> avg = ActorAverage(actor, horizon=4)
    >>> avg.update()                          # the first update copies the actor
    >>> with torch.no_grad():
    ...     _ = [p.add_(1.0) for p in actor.parameters()]
    >>> avg.update()                          # then each moves a quarter of the way
    >>> w, a = next(avg.actor.parameters()), next(actor.parameters())
    >>> bool(torch.allclose(w, a - 0.75, atol=1e-6)), avg.updates    # float32 rounding: within a few ulp of 1
    (True, 2)
"""
from __future__ import annotations

import math

import torch
from tensordict.nn import TensorDictSequential
from torch.optim.swa_utils import AveragedModel, get_ema_multi_avg_fn

__all__ = ["ActorAverage"]


class ActorAverage:
    """An exponential moving average of an actor's parameters.

    Args:
        actor: the live actor (a module; its parameters are averaged, its buffers taken as they are); the average
            follows this module.
        horizon (float): the average's horizon in updates (``decay = 1 - 1 / horizon``); at least 1 (1: the last
            actor).

    Raises:
        ValueError: a horizon below 1 or not finite.
    """

    def __init__(self, actor: torch.nn.Module, horizon: float) -> None:
        if not (math.isfinite(horizon) and horizon >= 1):
            raise ValueError(f"the average's horizon must be a number of updates >= 1, got {horizon}")
        self.horizon = float(horizon)
        self.decay = 1.0 - 1.0 / self.horizon
        self.source = actor
        self.model = AveragedModel(actor, multi_avg_fn=get_ema_multi_avg_fn(self.decay), use_buffers=False)

    @property
    def actor(self) -> torch.nn.Module:
        """The averaged actor (a copy of the live actor's module with the average's parameters)."""
        return self.model.module

    @property
    def updates(self) -> int:
        """Updates so far (0: the average is still the actor it was built from)."""
        return int(self.model.n_averaged)

    @torch.no_grad()
    def update(self) -> None:
        """Move the average towards the live actor's parameters (the first update copies them)."""
        self.model.update_parameters(self.source)

    def policy(self, normalizer: torch.nn.Module) -> TensorDictSequential:
        """The acting policy of the average: ``normalizer -> averaged actor``, the structure (and state-dict keys)
        of :func:`~bbhgg.modules.make_actor_critic`'s policy, the normaliser shared with the live one."""
        return TensorDictSequential(normalizer, self.actor)

    def state_dict(self) -> dict:
        """``{"horizon", "updates", "actor": the averaged actor's state dict}``."""
        return {"horizon": self.horizon, "updates": self.updates,
                "actor": {k: v.detach().clone() for k, v in self.actor.state_dict().items()}}

    def load_state_dict(self, state: dict) -> None:
        """Restore :meth:`state_dict`'s output.

        Raises:
            ValueError: the state's horizon is not this average's.
        """
        if float(state["horizon"]) != self.horizon:
            raise ValueError(f"this average's horizon is {self.horizon} updates, the state's {state['horizon']}")
        self.actor.load_state_dict(state["actor"])
        self.model.n_averaged.fill_(int(state["updates"]))
