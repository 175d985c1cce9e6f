"""Schedules: PenaltySchedule gives penalty_eta's values on a grid of configs, cycles and HGG stops (learnt through
observe, as the training loop learns it); EnergyShareSchedule the training loop's uniform share; both resume."""
from __future__ import annotations

import itertools

import pytest

from bbhgg.train.config import ExperimentConfig, MethodConfig, penalty_eta, penalty_is_scheduled
from bbhgg.train.schedules import EnergyShareSchedule, PenaltySchedule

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


def reference_share(cfg, eta, starved_at):
    """recipes/train.py's inline rule (as of this commit), copied: the share the loop sets before a cycle."""
    method = cfg.method
    share_on = ((not cfg.energy_uniform_at_full_eta or eta <= method.eta)
                and (cfg.energy_uniform_below <= 0 or starved_at is not None))
    return cfg.energy_uniform if share_on else 0.0


def test_energy_share_schedule_reproduces_the_training_loop():
    ratios = [1.0, 0.9, 0.5, 0.3, 0.05, 0.6, 0.01, 1.2] * 3
    n = 0
    for uniform, at_full, below, (eta, ramp) in itertools.product(
            [0.0, 0.2, 0.5], [False, True], [0.0, 0.1, 0.4], [(-1.0, 0), (-3.0, 0), (-3.0, 6)]):
        cfg = ExperimentConfig(method=MethodConfig(eta=eta, eta_warmup_cycles=4, eta_ramp_cycles=ramp),
                               energy_uniform=uniform, energy_uniform_at_full_eta=at_full, energy_uniform_below=below)
        penalty, share = PenaltySchedule.from_method(cfg.method), EnergyShareSchedule.from_config(cfg)
        starved_at = None
        for cycle, ratio in enumerate(ratios):
            e = penalty.eta_at(cycle)
            assert share.share(e) == reference_share(cfg, e, starved_at), (cfg, cycle)
            share.observe(cycle, ratio)
            if cfg.energy_uniform_below > 0 and starved_at is None and ratio < cfg.energy_uniform_below:
                starved_at = cycle
            n += 1
        assert share.starved_at == starved_at
    assert n == 54 * len(ratios)
    off = EnergyShareSchedule.from_config(ExperimentConfig(energy=False, energy_uniform=0.0))
    off.observe(0, 0.0)
    assert off.share(-1.0) == 0.0 and off.starved_at is None


def test_energy_share_state_round_trip_and_validation():
    a = EnergyShareSchedule(uniform=0.25, below=0.3)
    a.observe(3, 0.5)
    a.observe(4, 0.1)
    b = EnergyShareSchedule(uniform=0.25, below=0.3)
    assert b.share(-1.0) == 0.0
    b.load_state_dict(a.state_dict())
    assert b.starved_at == 4 and b.share(-1.0) == 0.25
    with pytest.raises(ValueError):
        EnergyShareSchedule(uniform=1.5)
    with pytest.raises(ValueError):
        EnergyShareSchedule(below=-0.1)
