"""Schedules: PenaltySchedule gives the values of the training loop's former rule (``penalty_eta``, kept below as the
reference) on a grid of configs, cycles and HGG stops (learnt through observe, as the training loop learns it), and
resumes."""
from __future__ import annotations

import itertools

import pytest

from bbhgg.train.config import MethodConfig
from bbhgg.train.schedules import PenaltySchedule


# the reference: the rule the training loop read from the config before the schedule object (git history)
def penalty_is_scheduled(method: MethodConfig) -> bool:
    if method.eta == -1.0:
        return False
    return bool(method.eta_warmup_cycles or method.eta_ramp_cycles or method.eta_final is not None
                or (method.hgg and method.eta_after_hgg_stop is not None))


def penalty_eta(method: MethodConfig, cycle: int, hgg_stopped_at: int | None) -> float:
    if cycle < method.eta_warmup_cycles:
        return -1.0
    start = method.eta_warmup_cycles                       # the first cycle with the penalty on
    if method.hgg and method.eta_after_hgg_stop is not None:
        if hgg_stopped_at is None or cycle <= hgg_stopped_at + method.eta_after_hgg_stop:
            return -1.0
        start = max(start, hgg_stopped_at + method.eta_after_hgg_stop + 1)
    if method.eta_final is not None:
        full = start + max(method.eta_ramp_cycles, 1) - 1   # the first cycle at eta
        if cycle >= full + method.eta_final_after:
            return float(method.eta_final)
    if method.eta_ramp_cycles > 0:
        share = min(1.0, (cycle - start + 1) / method.eta_ramp_cycles)
        return float(-1.0 + share * (method.eta + 1.0))
    return float(method.eta)


METHODS = [
    MethodConfig(name=name, hgg=hgg, eta=eta, eta_warmup_cycles=w, eta_after_hgg_stop=after, eta_ramp_cycles=r,
                 eta_final=final, eta_final_after=fa)
    for (name, hgg), eta, w, after, r, (final, fa) in itertools.product(
        [("real", True), ("her", False)], [-1.0, -2.0, -5.0], [0, 3, 10], [None, 0, 4], [0, 1, 5],
        [(None, 0), (-6.0, 0), (-7.5, 3)])
    if not (final is not None and eta == -1.0)
]
STOPS = [None, 0, 2, 7, 20]     # the cycle at whose end HGG's stop rule fires (None: never)


@pytest.mark.parametrize("stop", STOPS)
def test_penalty_schedule_reproduces_penalty_eta(stop):
    checked = 0
    for m in METHODS:
        sched = PenaltySchedule.from_method(m)
        assert sched.is_scheduled == penalty_is_scheduled(m)
        assert sched.harshest == m.final_eta
        known = None                                   # what the loop's counters["hgg_stopped_at"] holds
        for cycle in range(40):
            assert sched.eta_at(cycle) == penalty_eta(m, cycle, known if m.hgg else None), (m, stop, cycle)
            assert sched.eta_at(cycle) == penalty_eta(m, cycle, known)
            active = stop is None or cycle < stop      # the loop: sampler.update_stop(...) after the cycle
            sched.observe(cycle, hgg_active=active)
            if m.hgg and not active and known is None:
                known = cycle
            checked += 1
        assert sched.hgg_stopped_at == known
    assert checked == len(METHODS) * 40 and len(METHODS) > 300


def test_penalty_schedule_state_round_trip_and_validation():
    m = MethodConfig(name="real", hgg=True, eta=-5.0, eta_warmup_cycles=3, eta_after_hgg_stop=4, eta_ramp_cycles=5)
    a = PenaltySchedule.from_method(m)
    for c in range(10):
        a.observe(c, hgg_active=c < 6)
    b = PenaltySchedule.from_method(m)
    assert [b.eta_at(c) for c in range(30)] != [a.eta_at(c) for c in range(30)]
    b.load_state_dict(a.state_dict())
    assert [b.eta_at(c) for c in range(30)] == [a.eta_at(c) for c in range(30)] == [penalty_eta(m, c, 6) for c in range(30)]
    assert b(12) == a.eta_at(12)
    a.observe(20, hgg_active=False)                     # the first stop is kept
    assert a.hgg_stopped_at == 6
    no_hgg = PenaltySchedule(eta=-3.0, after_hgg_stop=2)
    no_hgg.observe(0, hgg_active=False)
    assert no_hgg.hgg_stopped_at is None and no_hgg.eta_at(0) == -3.0
    for bad in ({"eta": -0.5}, {"warmup_cycles": -1}, {"after_hgg_stop": -1}, {"eta": -2.0, "final_eta": -1.5}):
        with pytest.raises(ValueError):
            PenaltySchedule(**bad)
