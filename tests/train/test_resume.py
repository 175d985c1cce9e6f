"""bbhgg.train.resume: resume and fork restore every piece of a run, and refuse what does not belong."""
import json
import random

import numpy as np
import pytest
import torch

from bbhgg.train.checkpoint import save_checkpoint
from bbhgg.train.collect import Generator
from bbhgg.train.config import parse_config
from bbhgg.train.resume import fresh_counters, restore, rng_state, set_rng_state


class Collector:
    def __init__(self, seed):
        self.env, self.targets, self.frames = Generator(np.random.default_rng(seed)), Generator(np.random.default_rng(seed + 1)), 0

    def state_dict(self):
        return {"env": json.dumps(self.env.rng_state()), "targets": json.dumps(self.targets.rng_state())}

    def load_state_dict(self, s):
        self.env.set_rng_state(json.loads(s["env"]))
        self.targets.set_rng_state(json.loads(s["targets"]))
        self.frames = s.get("frames", self.frames)


class FakeTester(Generator):
    loaded = "never"

    def state_dict(self):
        return {"seed": 1, "pending": []}

    def load_state_dict(self, s):
        self.loaded = s


class Piece:
    """A learner, sampler, schedule or buffer that records what it is handed."""
    def __init__(self):
        self.got, self.active, self.value_weight, self.n_episodes = None, True, 0.0, 0
        self.loss = None

    def load_state_dict(self, s):
        self.got = s


def _pieces(seed=0):
    return dict(learner=Piece(), sync_policy=lambda: None, sampler=Piece(), schedule=Piece(), rb=Piece(),
                collector=Collector(seed), tester=FakeTester(np.random.default_rng(seed + 2)))


def _cfg(**kw):
    return parse_config({"task": {"name": "FetchPush"}, "method": {"name": "her"}, "hidden": 16, **kw})


def _write(run_dir, cfg, pieces, **counters):
    state = {"config": cfg.fingerprint(), "perception": None, "loss": {"w": torch.ones(2)},
             "sampler": {"s": 1}, "value_weight": 0.25, "counters": {**fresh_counters(), **counters},
             "rng": rng_state(pieces["collector"], pieces["tester"]), "tests": {"seed": 1, "pending": []}}
    save_checkpoint(run_dir, counters.get("cycle", 1), state)
    return state


def test_nothing_to_restore():
    assert restore(_cfg(), "unused", False, None, **_pieces()) == (fresh_counters(), {})


def test_resume_restores_every_piece_and_the_generators(tmp_path):
    cfg = _cfg()
    written = _pieces(0)
    np.random.seed(1)   # numpy's global generator is kept by its key (a resume regenerates from it; fresh after a seed)
    _write(tmp_path, cfg, written, cycle=4, env_steps=800, best_success=0.5, reached_at=2)
    a = (torch.rand(2), np.random.rand(), random.random(), written["collector"].env.rng.random(),
         written["collector"].targets.rng.random(), written["tester"].rng.random())
    fresh = _pieces(9)                                   # other seeds: everything comes from the checkpoint
    counters, logs = restore(cfg, tmp_path, True, None, **fresh)
    assert counters["cycle"] == 4 and counters["best_success"] == 0.5 and counters["reached_at"] == 2
    assert fresh["learner"].got["loss"]["w"].sum() == 2 and fresh["sampler"].got == {"s": 1}
    assert fresh["sampler"].value_weight == 0.25 and fresh["schedule"].got == {"hgg_stopped_at": None}
    assert fresh["collector"].frames == 800 and fresh["tester"].loaded == {"seed": 1, "pending": []}
    b = (torch.rand(2), np.random.rand(), random.random(), fresh["collector"].env.rng.random(),
         fresh["collector"].targets.rng.random(), fresh["tester"].rng.random())
    assert torch.equal(a[0], b[0]) and a[1:] == b[1:]
    assert logs is None or isinstance(logs, dict)


def test_fork_starts_its_own_records(tmp_path):
    cfg = _cfg()
    _write(tmp_path / "src", cfg, _pieces(), cycle=3, best_success=0.9, reached_at=1)
    fresh = _pieces()
    counters, logs = restore(cfg, tmp_path / "new", False, None, fork_from=tmp_path / "src", **fresh)
    assert counters["cycle"] == 3 and counters["best_success"] == -1.0 and counters["reached_at"] is None
    assert fresh["tester"].loaded is None and logs == {}


def test_refusals(tmp_path):
    _write(tmp_path, _cfg(), _pieces())
    with pytest.raises(SystemExit, match="another config"):
        restore(_cfg(hidden=32), tmp_path, True, None, **_pieces())
    other = parse_config({"task": {"name": "FetchMovingObstacle"}, "method": {"name": "her"}, "hidden": 16})
    with pytest.raises(SystemExit, match="it is a FetchPush run"):
        restore(other, tmp_path / "new", False, None, fork_from=tmp_path, **_pieces())
    with pytest.raises(SystemExit, match="cannot resume"):
        restore(_cfg(), tmp_path / "empty", True, None, **_pieces())


def test_a_worker_s_queued_tests_are_not_dropped_by_an_in_process_resume(tmp_path):
    """A run checkpointed with a test still queued in its worker, resumed with eval_async=false: refused, naming
    the remedy, instead of losing that test (and the best checkpoint it may give)."""
    from bbhgg.train.testing import InProcessTester

    class Env:
        def __init__(self):
            self.base_env, self.g = self, Generator(np.random.default_rng(0))

        def rng_state(self):
            return self.g.rng_state()

        def set_rng_state(self, s):
            self.g.set_rng_state(s)

    cfg, written = _cfg(), _pieces()
    state = _write(tmp_path, cfg, written, cycle=4)
    save_checkpoint(tmp_path, 5, {**state, "tests": {"seed": 1, "pending": [(4, {"w": torch.ones(2)}, None)]}})
    with pytest.raises(SystemExit, match=r"cannot resume from .*latest-000005: it holds 1 test\(s\) queued .*"
                                         r"\(cycle 4\).*eval_async=true"):
        restore(cfg, tmp_path, True, None, **{**_pieces(), "tester": InProcessTester(Env(), None, every=2)})


def test_older_checkpoints_generator_list():
    c, t = Collector(0), FakeTester(np.random.default_rng(1))
    old = {"torch": torch.get_rng_state(), "numpy": np.random.get_state()[1].tolist(), "python": random.getstate()[1],
           "envs": [json.dumps(c.env.rng_state()), json.dumps(t.rng_state()), json.dumps(c.targets.rng_state())]}
    a = (c.env.rng.random(), t.rng.random(), c.targets.rng.random())
    set_rng_state(old, c, t)
    assert (c.env.rng.random(), t.rng.random(), c.targets.rng.random()) == a
