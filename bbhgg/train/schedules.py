"""Schedules of a training run as small objects with a ``state_dict``: the collision penalty's eta, and the
uniform share of the energy-based episode draws.

A schedule is built from a run's config (:meth:`PenaltySchedule.from_method`), answers what holds during a cycle,
learns the events it depends on through ``observe`` (HGG's curriculum stop) and keeps those events in its
``state_dict``, so a resumed run continues the same schedule. The schedule is not in the paper (eq. 14 has one
fixed eta); docs/development.md records why it exists.

Examples:
    >>> from bbhgg.train.config import MethodConfig
    >>> p = PenaltySchedule.from_method(MethodConfig(name="real", hgg=True, eta=-5.0, eta_after_hgg_stop=2))
    >>> for cycle in range(6):
    ...     p.observe(cycle, hgg_active=cycle < 1)       # HGG's stop rule fires at the end of cycle 1
    >>> [p.eta_at(c) for c in range(2, 6)], p.state_dict()
    ([-1.0, -1.0, -5.0, -5.0], {'hgg_stopped_at': 1})
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any

__all__ = ["PenaltySchedule", "PenaltyHolders", "EnergyShare"]


@dataclass
class PenaltySchedule:
    """The collision penalty eta of eq. 14 in force during each cycle (counted from 0).

    The penalty is off (eta = -1, a collision step costs what any step away from the goal costs) for the first
    ``warmup_cycles`` cycles and, when ``after_hgg_stop`` is set and the method uses HGG, until HGG has run that
    many cycles on the targets after its stop rule fired (at the end of cycle ``hgg_stopped_at``, learnt through
    :meth:`observe`). Once both have passed, the penalty steps to ``eta`` or, with ``ramp_cycles`` = R > 0, goes
    linearly from -1 to ``eta`` over R cycles (the first penalised cycle runs at -1 + (eta + 1) / R). With
    ``final_eta`` set, once the penalty has been at ``eta`` for ``final_after`` cycles it steps to ``final_eta``.
    Built from the ``MethodConfig`` fields ``eta``, ``eta_warmup_cycles``, ``eta_after_hgg_stop``,
    ``eta_ramp_cycles``, ``eta_final``, ``eta_final_after``.

    Attributes:
        eta (float): the penalty (<= -1).
        warmup_cycles (int): cycles at -1 first.
        after_hgg_stop (int, optional): with ``hgg``: cycles at -1 after HGG's stop (None: no such wait).
        ramp_cycles (int): cycles of the linear ramp from -1 to ``eta`` (0: a step).
        final_eta (float, optional): a second, harsher penalty (<= eta) after ``final_after`` cycles at eta.
        final_after (int): see ``final_eta``.
        hgg (bool): the method runs HGG (``after_hgg_stop`` applies).
        hgg_stopped_at (int, optional): the cycle at whose end HGG's curriculum stopped (state; None: not yet).

    Examples:
        >>> from bbhgg.train.config import MethodConfig
        >>> m = PenaltySchedule.from_method(MethodConfig(name="real", hgg=True, eta=-5.0, eta_warmup_cycles=30,
        ...                                              eta_after_hgg_stop=10))
        >>> m.eta_at(40)
        -1.0
        >>> m.load_state_dict({"hgg_stopped_at": 32}); m.eta_at(42), m.eta_at(43)
        (-1.0, -5.0)
        >>> PenaltySchedule(eta=-3.0).eta_at(0)
        -3.0
        >>> r = PenaltySchedule(eta=-5.0, warmup_cycles=10, ramp_cycles=4)
        >>> [r.eta_at(c) for c in range(9, 15)], r.is_scheduled
        ([-1.0, -2.0, -3.0, -4.0, -5.0, -5.0], True)
        >>> f = PenaltySchedule(eta=-2.0, warmup_cycles=10, ramp_cycles=2, final_eta=-5.0, final_after=3)
        >>> [f.eta_at(c) for c in range(9, 16)], f.harshest    # full eta from cycle 11: 11, 12, 13 at -2
        ([-1.0, -1.5, -2.0, -2.0, -2.0, -5.0, -5.0], -5.0)
    """

    eta: float = -1.0
    warmup_cycles: int = 0
    after_hgg_stop: int | None = None
    ramp_cycles: int = 0
    final_eta: float | None = None
    final_after: int = 0
    hgg: bool = False
    hgg_stopped_at: int | None = None

    def __post_init__(self) -> None:
        if self.eta > -1:
            raise ValueError(f"eta must be <= -1, got {self.eta}")
        if self.warmup_cycles < 0 or self.ramp_cycles < 0 or self.final_after < 0:
            raise ValueError("warmup_cycles, ramp_cycles and final_after must be >= 0")
        if self.after_hgg_stop is not None and self.after_hgg_stop < 0:
            raise ValueError(f"after_hgg_stop must be >= 0 or None, got {self.after_hgg_stop}")
        if self.final_eta is not None and self.final_eta > self.eta:
            raise ValueError(f"final_eta must be <= eta, got {self.final_eta} after {self.eta}")

    @classmethod
    def from_method(cls, method: Any, hgg_stopped_at: int | None = None) -> PenaltySchedule:
        """From a :class:`~bbhgg.train.config.MethodConfig` (its ``eta*`` fields and ``hgg``)."""
        return cls(eta=float(method.eta), warmup_cycles=int(method.eta_warmup_cycles),
                   after_hgg_stop=method.eta_after_hgg_stop, ramp_cycles=int(method.eta_ramp_cycles),
                   final_eta=None if method.eta_final is None else float(method.eta_final),
                   final_after=int(method.eta_final_after), hgg=bool(method.hgg), hgg_stopped_at=hgg_stopped_at)

    @property
    def harshest(self) -> float:
        """The harshest penalty the schedule reaches (``final_eta`` if set, else ``eta``)."""
        return float(self.eta if self.final_eta is None else self.final_eta)

    @property
    def is_scheduled(self) -> bool:
        """Does eta change during a run? Then stored collision rewards go stale and every sampled reward must be
        recomputed."""
        if self.eta == -1.0:
            return False
        return bool(self.warmup_cycles or self.ramp_cycles or self.final_eta is not None
                    or (self.hgg and self.after_hgg_stop is not None))

    def eta_at(self, cycle: int) -> float:
        """The penalty in force during ``cycle``, given the HGG stop observed so far."""
        if cycle < self.warmup_cycles:
            return -1.0
        start = self.warmup_cycles                              # the first cycle with the penalty on
        if self.hgg and self.after_hgg_stop is not None:
            if self.hgg_stopped_at is None or cycle <= self.hgg_stopped_at + self.after_hgg_stop:
                return -1.0
            start = max(start, self.hgg_stopped_at + self.after_hgg_stop + 1)
        if self.final_eta is not None:
            full = start + max(self.ramp_cycles, 1) - 1          # the first cycle at eta
            if cycle >= full + self.final_after:
                return float(self.final_eta)
        if self.ramp_cycles > 0:
            share = min(1.0, (cycle - start + 1) / self.ramp_cycles)
            return float(-1.0 + share * (self.eta + 1.0))
        return float(self.eta)

    __call__ = eta_at

    def observe(self, cycle: int, hgg_active: bool) -> None:
        """Record the end of ``cycle``: ``hgg_active`` is whether HGG's curriculum still runs after it (the
        training recipe's ``sampler.update_stop(...)``). The first cycle it is off is kept as ``hgg_stopped_at``
        (only for a method with HGG)."""
        if self.hgg and not hgg_active and self.hgg_stopped_at is None:
            self.hgg_stopped_at = int(cycle)

    def state_dict(self) -> dict:
        return {"hgg_stopped_at": self.hgg_stopped_at}

    def load_state_dict(self, state: dict) -> None:
        v = state["hgg_stopped_at"]
        self.hgg_stopped_at = None if v is None else int(v)


class PenaltyHolders:
    """The objects that hold the collision penalty of a run (anything with an ``eta`` attribute: the training
    env's :class:`~bbhgg.transforms.CollisionPenaltyReward`, HER's reward callable), handed over once, and the
    :class:`PenaltySchedule` that sets them: :meth:`apply` puts the eta of a cycle in force in all of them.

    Collector workers keep their own reward transforms at ``method.eta``; with a warm-up HER recomputes every
    sampled reward here (``recompute="all"``), so what the workers stored is never learned from.

    Args:
        schedule (PenaltySchedule): eta per cycle.
        holders: the penalty's holders.

    Examples:
        >>> from types import SimpleNamespace
        >>> env_reward, her_reward = SimpleNamespace(eta=-5.0), SimpleNamespace(eta=-5.0)
        >>> p = PenaltyHolders(PenaltySchedule(eta=-5.0, warmup_cycles=1), [env_reward, her_reward])
        >>> p.apply(0), env_reward.eta, her_reward.eta, p.apply(1), her_reward.eta
        (-1.0, -1.0, -1.0, -5.0, -5.0)
    """

    def __init__(self, schedule: PenaltySchedule, holders) -> None:
        self.schedule, self.holders = schedule, list(holders)

    def apply(self, cycle: int) -> float:
        """Set the eta in force during ``cycle`` in every holder; returns it."""
        eta = self.schedule.eta_at(cycle)
        for h in self.holders:
            h.eta = eta
        return eta


@dataclass
class EnergyShare:
    """The uniform share mixed into the energy-based episode draws (:class:`~bbhgg.replay.EnergySampler`'s
    ``uniform``) during each cycle.

    Energy-based prioritisation draws an episode by the energy of its object's trajectory, so episodes whose puck
    never moved are almost never drawn: a policy that stops touching the puck (parks) is then not corrected from
    its own episodes. ``share`` mixes ``share / n_episodes`` of uniform draws in; with ``below`` > 0 only from the
    cycle after the first one whose new episodes were drawn below ``below`` times their share of the buffer
    (``train/energy_newest_ratio``, the parking signal, learnt through :meth:`observe`), then for good. Not in the
    paper. Built from the ``ExperimentConfig`` fields ``energy_uniform`` and ``energy_uniform_below``.

    Attributes:
        share (float): the uniform share, in [0, 1] (0: the original prioritisation).
        below (float): the starvation ratio that switches the share on (0: on from the start).
        starved_at (int, optional): the cycle at whose end the new episodes were first starved (state).

    Examples:
        >>> e = EnergyShare(share=0.2, below=0.25)
        >>> e.current, e.observe(3, newest_ratio=1.4), e.current
        (0.0, None, 0.0)
        >>> e.observe(4, newest_ratio=0.1), e.current, e.observe(6, newest_ratio=0.0)
        (4, 0.2, 4)
        >>> EnergyShare(share=0.2).current, EnergyShare().current
        (0.2, 0.0)
    """

    share: float = 0.0
    below: float = 0.0
    starved_at: int | None = None

    def __post_init__(self) -> None:
        if not 0.0 <= self.share <= 1.0:
            raise ValueError(f"share must be in [0, 1], got {self.share}")
        if self.below < 0:
            raise ValueError(f"below must be >= 0, got {self.below}")
        if self.below > 0 and self.share == 0:
            raise ValueError("below needs a share > 0: it says when the share starts")

    @property
    def current(self) -> float:
        """The uniform share in force now (for the next cycle), given the starvation observed so far."""
        return self.share if (self.below <= 0 or self.starved_at is not None) else 0.0

    def observe(self, cycle: int, newest_ratio: float) -> int | None:
        """Record the end of ``cycle``, whose new episodes were drawn at ``newest_ratio`` times their buffer
        share; returns :attr:`starved_at`."""
        if self.below > 0 and self.starved_at is None and newest_ratio < self.below:
            self.starved_at = int(cycle)
        return self.starved_at

    def state_dict(self) -> dict:
        return {"energy_starved_at": self.starved_at}

    def load_state_dict(self, state: dict) -> None:
        v = state.get("energy_starved_at")
        self.starved_at = None if v is None else int(v)
