"""bbhgg.train.testing: when a cycle is tested, the in-process and worker testers, best and reached."""
import pytest
import torch

import bbhgg.train.testing as testing
from bbhgg.train.checkpoint import list_checkpoints, load_checkpoint
from bbhgg.train.testing import InProcessTester, RankedTests, WorkerTester, result_summary


def _result(success, n0=None):
    return {"success": success, "success_N0": success if n0 is None else n0, "success_N2": success,
            "success_N4": success, "contact_steps": 0.0, "collision_steps": 0.0, "final_distance": 0.1,
            "outcome_untouched": 1.0, "seconds": 1.0, "cpu_seconds": 0.5}


def test_due_every_and_last():
    t = InProcessTester(None, None, every=3)
    assert [s for s in range(1, 11) if t.due(s, total=10)] == [3, 6, 9, 10]


def test_in_process_runs_only_when_due(monkeypatch):
    calls = []
    monkeypatch.setattr(testing, "evaluate", lambda env, policy, goal_centres: calls.append(goal_centres) or _result(0.5))
    t = InProcessTester("env", "centres", every=2)
    assert t.run(1, 5, "policy", payload=lambda: pytest.fail("no payload in process")) == (None, [])
    test, arrived = t.run(2, 5, "policy", payload=lambda: pytest.fail("no payload in process"))
    assert test["success"] == 0.5 and arrived == [(2, test, None)] and calls == ["centres"]
    assert t.state_dict() is None and not t.is_async


class FakeAsync:
    def __init__(self):
        self.queue, self.loaded = [], None

    def submit(self, step, policy, payload=None):
        self.queue.append((step, _result(step / 10), payload))

    def ready(self):
        out, self.queue = self.queue[:1], self.queue[1:]
        return out

    def wait_all(self):
        out, self.queue = self.queue, []
        return out

    def state_dict(self):
        return {"seed": 1, "pending": list(self.queue)}

    def load_state_dict(self, state):
        self.loaded = state


def test_worker_tester_queues_with_payload_and_drains_at_the_end():
    fake = FakeAsync()
    t = WorkerTester(fake, every=2, seed=10_000)
    made = []
    payload = lambda: made.append(1) or {"p": len(made)}   # noqa: E731
    assert t.run(1, 4, "policy", payload) == (None, [])
    assert not made                                       # not due: no payload taken
    assert t.run(2, 4, "policy", payload) == (None, [(2, _result(0.2), {"p": 1})])
    t.run(3, 4, "policy", payload)
    _, arrived = t.run(4, 4, "policy", payload)          # the last cycle: every queued test
    assert [a[0] for a in arrived] == [4] and t.is_async
    t.load_state_dict(None)
    assert fake.loaded is None
    t.load_state_dict({"seed": 1, "pending": [1]})
    assert fake.loaded == {"seed": 1, "pending": [1]}
    s = t.rng_state()
    a = t.generator.rng.random()
    t.set_rng_state(s)
    assert t.generator.rng.random() == a


def test_records_rank_best_and_keep_only_the_first_reached(tmp_path, capsys):
    r = RankedTests(tmp_path, {0: (0.5, ">=")}, keep_best=2)
    counters = {"best_success": -1.0, "reached_at": None}
    r.observe([(2, _result(0.2, n0=0.6), None), (4, _result(0.6, n0=0.7), None)], counters)
    assert r.best[0] == 4 and r.reached[0] == 2 and counters == {"best_success": 0.6, "reached_at": 2}
    assert "cycle 2 meets" in capsys.readouterr().out
    r.observe([(6, _result(0.4, n0=0.9), None)], counters)   # neither better nor the first at the line
    assert r.best is None and r.reached is None and counters["reached_at"] == 2
    r.observe([(8, _result(0.4), None)], counters)
    assert r.best is None


def test_records_save_best_and_reached(tmp_path):
    r = RankedTests(tmp_path, {0: (0.5, ">=")}, keep_best=1)
    counters = {"best_success": -1.0, "reached_at": None, "cycle": 3}
    weights = {"loss": {"w": torch.ones(2)}, "counters": dict(counters)}
    r.observe([(3, _result(0.8), weights)], counters)   # a worker's test: its payload's weights
    r.save({"loss": {"w": torch.zeros(2)}, "counters": counters, "rng": {}, "tests": None})
    best, _ = load_checkpoint(tmp_path, "best")
    reached, _ = load_checkpoint(tmp_path, "reached")
    assert torch.equal(best["loss"]["w"], torch.ones(2)) and best["counters"]["best_success"] == 0.8
    assert reached["counters"]["reached_at"] == 3 and reached["test"]["success"] == 0.8
    assert len(list_checkpoints(tmp_path, "best")) == 1


def test_checkpoint_state_and_summary():
    state = {"loss": 1, "rng": 2, "tests": 3, "counters": {"cycle": 1}}
    assert testing.tested_state(state, _result(1.0), None) == {"loss": 1, "counters": {"cycle": 1}}
    assert result_summary([], False) == "test -"
    assert result_summary([(2, _result(0.5), None)], False) == "test 0.50 (N0 0.50, untouched 1.00)"


def test_make_tester_builds_no_test_env_for_worker_tests(monkeypatch):
    """eval_async: the tests run in the worker, so no test env is built here (it would draw from torch's generator
    and hold 100 simulations for nothing); else one in-process env of eval_episodes simulations."""
    from bbhgg.train import builder
    from bbhgg.train.config import parse_config

    built = []
    monkeypatch.setattr(builder, "make_task_env", lambda cfg, n, seed, **kw: built.append((n, seed)) or pytest.fail("no env"))

    class Async:
        def __init__(self, cfg, n, seed):
            self.args = (n, seed)

    monkeypatch.setattr(testing, "AsyncTester", Async)
    cfg = parse_config({"task": {"name": "FetchPush"}, "method": {"name": "her"}, "eval_async": True,
                        "eval_episodes": 4, "eval_every": 3, "seed": 2})
    t = testing.make_tester(cfg)
    assert isinstance(t, WorkerTester) and t.tester.args == (4, 10_002) and t.every == 3 and built == []
    cfg = parse_config({"task": {"name": "FetchPush"}, "method": {"name": "her"}, "eval_episodes": 2, "seed": 1})
    monkeypatch.undo()
    t = testing.make_tester(cfg)
    assert isinstance(t, InProcessTester) and t.env.batch_size == (2,) and t.env.base_env.task.name == "FetchPush"


def test_busy_flags():
    assert InProcessTester(None, None, every=1).busy is False

    class Running(FakeAsync):
        busy = True

    assert WorkerTester(Running(), every=2, seed=0).busy is True


def test_in_process_tester_refuses_the_tests_a_worker_left_queued():
    t = InProcessTester(None, None, every=2)
    t.load_state_dict(None)                                      # an in-process run's checkpoint
    t.load_state_dict({"seed": 3, "pending": []})                # a worker's, nothing queued
    with pytest.raises(ValueError, match=r"3 test\(s\) queued for a test worker \(cycle 4, 6\).*eval_async=true"):
        t.load_state_dict({"seed": 3, "pending": [(4, {}, None), (4, {}, {"average_of": None}), (6, {}, None)]})


# --- the average of the actor, tested beside the live one --------------------------------------------------------
class _SeededEnv:
    """A stand-in test env whose episodes are its generator's next draws: the same state, the same episodes."""

    def __init__(self):
        self.base_env, self.state = self, 0

    def rng_state(self):
        return {"s": self.state}

    def set_rng_state(self, state):
        self.state = state["s"]


def test_in_process_tests_the_average_on_the_same_episodes_and_leaves_the_generator_as_the_live_test_did(monkeypatch):
    def fake_evaluate(env, policy, goal_centres):
        env.state += 1                                   # a test draws its episodes
        return {**_result(0.5 if policy == "live" else 0.7), "episodes_from": env.state}

    monkeypatch.setattr(testing, "evaluate", fake_evaluate)
    env = _SeededEnv()
    t = InProcessTester(env, None, every=1)
    test, arrived = t.run(1, 3, "live", payload=lambda: None, average="avg")
    assert test["success"] == 0.5 and arrived[0] == (1, test, None)
    step, avg, payload = arrived[1]
    assert (step, avg["success"], avg["policy"], payload) == (1, 0.7, "average", None)
    assert avg["episodes_from"] == test["episodes_from"] == 1     # the same episodes
    assert env.state == 1                                          # the live test's sequence goes on unchanged
    assert t.run(2, 3, "live", payload=lambda: None)[1][0][1]["episodes_from"] == 2


def test_worker_tester_queues_the_average_after_the_live_test_and_tags_it():
    fake = FakeAsync()
    t = WorkerTester(fake, every=1, seed=0)
    _, arrived = t.run(1, 2, "live", lambda: {"p": 1}, average="avg")
    assert arrived == [(1, _result(0.1), {"p": 1})]                  # FakeAsync hands back one per call
    queued = fake.state_dict()["pending"]
    assert queued == [(1, _result(0.1), {testing._AVERAGE: {"p": 1}})]   # what a resume queues again
    _, arrived = t.run(2, 2, "live", lambda: {"p": 2}, average="avg")    # the last cycle: everything
    assert [(s, r.get("policy", "live"), p) for s, r, p in arrived] == [
        (1, "average", {"p": 1}), (2, "live", {"p": 2}), (2, "average", {"p": 2})]


def test_the_average_s_ranking_has_its_own_logs_tags_and_counters(tmp_path, capsys):
    class Logger:
        def __init__(self):
            self.rows = []

        def log_scalar(self, k, v, step):
            self.rows.append((k, step))

    live = RankedTests(tmp_path, {0: (0.5, ">=")}, keep_best=2)
    avg = RankedTests(tmp_path, {0: (0.5, ">=")}, keep_best=2, policy="average")
    counters = {"best_success": -1.0, "reached_at": None, "cycle": 2}
    arrived = [(2, _result(0.4), {"loss": {"w": torch.ones(1)}, "counters": {"cycle": 2}}),
               (2, {**_result(0.6), "policy": "average"},
                {"loss": {"w": torch.ones(1)}, "actor_average": {"w": torch.full((1,), 2.0)}, "counters": {"cycle": 2}})]
    logger = Logger()
    for r in (live, avg):
        r.observe(arrived, counters, logger)
    assert counters == {"best_success": 0.4, "reached_at": None, "cycle": 2, "best_average_success": 0.6,
                        "reached_average_at": 2}
    assert "the test of the average actor of cycle 2 meets" in capsys.readouterr().out
    logged = {k for k, _ in logger.rows}
    assert {"test/success", "time/test_wall", "test_average/success", "test_average/success_N4",
            "time/test_average_wall", "time/test_average_cpu"} <= logged
    assert not any(k.startswith("test_average/") for k, _ in logger.rows[:len(logger.rows) // 2])
    for r in (live, avg):
        r.save({"loss": {"w": torch.zeros(1)}, "counters": counters, "rng": {}, "tests": None})
    assert (tmp_path / "best").exists() and (tmp_path / "best_average").exists()
    assert (tmp_path / "reached_average").exists() and not (tmp_path / "reached").exists()
    best, _ = load_checkpoint(tmp_path, "best_average")
    assert best["tested"] == "average" and best["counters"]["best_average_success"] == 0.6
    assert torch.equal(best["actor_average"]["w"], torch.full((1,), 2.0))
    assert "tested" not in load_checkpoint(tmp_path, "best")[0]
    with pytest.raises(ValueError, match="policy must be one of"):
        RankedTests(tmp_path, None, 1, policy="target")


def test_in_process_tests_are_logged_by_the_ranking_without_a_cost():
    rows = []

    class Logger:
        def log_scalar(self, k, v, step):
            rows.append((k, v, step))

    RankedTests("unused", None, 1).observe([(3, _result(0.25), None)], {"best_success": -1.0, "reached_at": None},
                                           Logger())
    assert ("test/success", 0.25, 3) in rows and not any(k.startswith("time/") for k, _, _ in rows)
