"""Configs reject what cannot run; checkpoints are atomic and fall back past a broken one."""
from __future__ import annotations

import pytest
import torch

from bbhgg.train import CheckpointError, load_checkpoint, parse_config, save_checkpoint
from bbhgg.train.checkpoint import CheckpointWarning, list_checkpoints
from bbhgg.train.config import fingerprints_match
from bbhgg.train.schedules import PenaltySchedule


def penalty_eta(method, cycle, hgg_stopped_at):
    """The eta the loop uses during ``cycle`` given HGG's stop (the PenaltySchedule built from the method)."""
    return PenaltySchedule.from_method(method, hgg_stopped_at=hgg_stopped_at).eta_at(cycle)


def penalty_is_scheduled(method):
    return PenaltySchedule.from_method(method).is_scheduled


@pytest.mark.parametrize("bad, match", [
    ({"method": {"name": "sac"}}, "unknown method 'sac'; known methods: her, hgg, ghgg"),
    ({"task": {"name": "FetchFly"}}, "unknown task 'FetchFly'; known tasks: FetchMovingObstacle"),
    ({"method": {"name": "hgg", "eta": -0.5}}, "eta must be <= -1"),
    ({"method": {"name": "hgg", "distance": "manhattan"}}, "unknown distance"),
    ({"cycles": 0}, "cycles must be positive"),
    ({"lr": 0.1}, "unknown ExperimentConfig keys"),
    ({"q_min": 5.0}, "q_min must be negative"),
    ({"method": {"name": "real", "graph_obstacles": "sometimes"}}, "unknown graph_obstacles"),
    ({"max_cycles": 0}, "max_cycles must be positive"),
    ({"stop_at_reach": True}, "unknown ExperimentConfig keys"),          # a removed knob
    ({"method": {"name": "real", "hold_unseen": True}}, "unknown MethodConfig keys"),
    ({"learner": {"name": "sac"}}, "unknown learner 'sac'; known: ddpg, td3"),
])
def test_bad_configs(bad, match):
    with pytest.raises(ValueError, match=match):
        parse_config(bad)


def test_fingerprint_ignores_schedule_length_and_paths():
    m = {"name": "hgg", "hgg": True}
    a = parse_config({"task": {"name": "FetchPush", "epochs": 1}, "method": m, "run_dir": "a"})
    b = parse_config({"task": {"name": "FetchPush", "epochs": 5}, "method": m, "run_dir": "b"})
    c = parse_config({"task": {"name": "FetchPush", "epochs": 5}, "method": m, "seed": 3})
    d = parse_config({"task": {"name": "FetchPush", "epochs": 5}, "method": m, "max_cycles": 7})
    e = parse_config({"task": {"name": "FetchPush", "epochs": 5}, "method": m, "eval_every": 3, "threads": 1})
    assert a.fingerprint() == b.fingerprint() == d.fingerprint() == e.fingerprint() != c.fingerprint()


def test_fingerprints_of_run_folders_from_before_the_knob_removal():
    """A checkpoint written with the former top-level lr_actor / lr_critic / tau and the removed knobs at their
    inert values is resumable; one that set a removed knob, or another learning rate, is not."""
    cfg = parse_config({"method": {"name": "real", "hgg": True, "eta": -5.0}})
    old = cfg.fingerprint()
    old.update(old.pop("learner"))
    del old["name"], old["policy_delay"], old["policy_noise"], old["noise_clip"], old["critics"], old["precision"]
    old.update({"energy_uniform": 0.0, "energy_uniform_at_full_eta": False, "energy_uniform_below": 0.0,
                "best_at_final_eta": False})
    old["method"] = {**old["method"], "hgg_value_weight": None}
    assert fingerprints_match(old, cfg.fingerprint())
    assert not fingerprints_match({**old, "energy_uniform": 0.3}, cfg.fingerprint())
    assert not fingerprints_match({**old, "best_at_final_eta": True}, cfg.fingerprint())
    assert not fingerprints_match({**old, "lr_actor": 1e-4}, cfg.fingerprint())


def test_checkpoint_round_trip_and_pointer(tmp_path):
    for step in range(1, 4):
        save_checkpoint(tmp_path, step, {"step": step, "w": torch.full((3,), float(step))})
    state, folder = load_checkpoint(tmp_path)
    assert state["step"] == 3 and folder.name == "latest-000003"
    assert [p.name for p in list_checkpoints(tmp_path)] == ["latest-000002", "latest-000003"]  # keep=2


def test_truncated_checkpoint_falls_back_to_the_previous(tmp_path):
    save_checkpoint(tmp_path, 1, {"step": 1})
    folder = save_checkpoint(tmp_path, 2, {"step": 2, "big": torch.zeros(1000)})
    data = (folder / "state.safetensors").read_bytes()
    (folder / "state.safetensors").write_bytes(data[: len(data) // 2])      # a write cut short
    with pytest.warns(CheckpointWarning, match="latest-000002/state.safetensors"):
        state, used = load_checkpoint(tmp_path)
    assert state["step"] == 1 and used.name == "latest-000001"
    (used / "state.json").write_bytes(b"garbage")
    with pytest.raises(CheckpointError, match="no intact 'latest' checkpoint"), pytest.warns(CheckpointWarning):
        load_checkpoint(tmp_path)


def test_missing_checkpoint(tmp_path):
    with pytest.raises(CheckpointError, match="no 'latest' checkpoint"):
        load_checkpoint(tmp_path)


def test_killed_write_keeps_previous(tmp_path, monkeypatch):
    save_checkpoint(tmp_path, 1, {"step": 1})

    def boom(path):
        raise KeyboardInterrupt("killed while writing the replay buffer")

    with pytest.raises(KeyboardInterrupt):
        save_checkpoint(tmp_path, 2, {"step": 2}, extra_dirs={"replay": boom})
    state, used = load_checkpoint(tmp_path)
    assert state["step"] == 1 and (tmp_path / "latest").read_text().strip() == "latest-000001"


def test_fingerprints_of_older_checkpoints_still_match():
    """A field added later (absent from an old checkpoint) matches only while this run keeps its default."""
    from bbhgg.train.config import fingerprints_match
from bbhgg.train.schedules import PenaltySchedule


def penalty_eta(method, cycle, hgg_stopped_at):
    """The eta the loop uses during ``cycle`` given HGG's stop (the PenaltySchedule built from the method)."""
    return PenaltySchedule.from_method(method, hgg_stopped_at=hgg_stopped_at).eta_at(cycle)


def penalty_is_scheduled(method):
    return PenaltySchedule.from_method(method).is_scheduled

    cfg = parse_config({"task": {"name": "FetchMovingObstacle"}, "method": {"name": "real", "hgg": True}})
    old = cfg.fingerprint()
    del old["method"]["eta_warmup_cycles"], old["method"]["boxes"]
    assert fingerprints_match(old, cfg.fingerprint())
    changed = parse_config({"task": {"name": "FetchMovingObstacle"},
                            "method": {"name": "real", "hgg": True, "eta_warmup_cycles": 5}})
    assert not fingerprints_match(old, changed.fingerprint())
    other = parse_config({"task": {"name": "FetchMovingObstacle"}, "method": {"name": "real", "hgg": True}, "seed": 3})
    assert not fingerprints_match(cfg.fingerprint(), other.fingerprint())
    assert fingerprints_match(cfg.fingerprint(), cfg.fingerprint())
    # a simulator-box run saved the encoder paths of an older default: they do not matter to it
    legacy = cfg.fingerprint()
    legacy["method"].update(encoder=".cache/perception/bbox/bbox_encoder.pt", index_dir=".cache/perception/index")
    assert fingerprints_match(legacy, cfg.fingerprint())
    # for an encoder-box run they do
    pix = parse_config({"task": {"name": "FetchMovingObstacle"}, "method": {"name": "bbox_hgg", "boxes": "encoder"}})
    moved = pix.fingerprint()
    moved["method"]["encoder"] = "elsewhere.pt"
    assert not fingerprints_match(moved, pix.fingerprint())


class TestPenaltySchedule:
    """The collision penalty's two warm-ups (fixed cycles, then cycles after HGG's stop rule fired)."""

    def _method(self, **kw):
        from bbhgg.train.config import MethodConfig

        return MethodConfig(**{"name": "real", "hgg": True, "eta": -5.0, **kw})

    def test_no_warmup_is_eta_from_the_start(self):
        assert penalty_eta(self._method(), 0, None) == -5.0

    def test_fixed_warmup(self):
        m = self._method(eta_warmup_cycles=30)
        assert [penalty_eta(m, c, None) for c in (0, 29, 30)] == [-1.0, -1.0, -5.0]

    def test_waits_for_hgg_stop(self):
        m = self._method(eta_warmup_cycles=30, eta_after_hgg_stop=10)
        assert penalty_eta(m, 100, None) == -1.0          # HGG never stopped: no penalty
        # stop rule fired at the end of cycle 32: cycles 33..42 run on the targets without the penalty
        assert [penalty_eta(m, c, 32) for c in (33, 42, 43)] == [-1.0, -1.0, -5.0]
        # stopped early: the fixed warm-up still holds
        assert [penalty_eta(m, c, 3) for c in (13, 29, 30)] == [-1.0, -1.0, -5.0]

    def test_without_hgg_the_stop_wait_is_ignored(self):
        m = self._method(hgg=False, eta_after_hgg_stop=10)
        assert penalty_eta(m, 0, None) == -5.0

    def test_negative_wait_is_refused(self):
        with pytest.raises(ValueError, match="eta_after_hgg_stop"):
            parse_config({"method": {"name": "real", "eta_after_hgg_stop": -1}})

    def test_ramp_after_fixed_warmup(self):
        m = self._method(eta_warmup_cycles=30, eta_ramp_cycles=8)
        etas = [penalty_eta(m, c, None) for c in range(29, 40)]
        assert etas[0] == -1.0 and etas[1] == pytest.approx(-1.5) and etas[8:] == [-5.0] * 3
        assert all(a > b for a, b in zip(etas[:9], etas[1:9]))          # strictly down to eta, then flat

    def test_ramp_starts_after_the_hgg_stop_wait(self):
        m = self._method(eta_warmup_cycles=30, eta_after_hgg_stop=0, eta_ramp_cycles=4)
        assert penalty_eta(m, 40, None) == -1.0                         # HGG still running
        # stopped at the end of cycle 44: the ramp runs over cycles 45..48
        assert [penalty_eta(m, c, 44) for c in (44, 45, 46, 47, 48, 60)] == [-1.0, -2.0, -3.0, -4.0, -5.0, -5.0]
        # stopped before the fixed warm-up ended: the ramp starts at cycle 30
        assert [penalty_eta(m, c, 5) for c in (29, 30, 33)] == [-1.0, -2.0, -5.0]

    def test_which_schedules_need_every_reward_recomputed(self):
        assert not penalty_is_scheduled(self._method())                              # eta from the start
        assert penalty_is_scheduled(self._method(eta_warmup_cycles=1))
        assert penalty_is_scheduled(self._method(eta_ramp_cycles=5))
        assert penalty_is_scheduled(self._method(eta_after_hgg_stop=0))
        assert not penalty_is_scheduled(self._method(hgg=False, eta_after_hgg_stop=0))   # no HGG: no wait
        assert not penalty_is_scheduled(self._method(eta=-1.0, eta_warmup_cycles=30))    # no penalty at all

    def test_negative_ramp_is_refused(self):
        with pytest.raises(ValueError, match="eta_ramp_cycles"):
            parse_config({"method": {"name": "real", "eta_ramp_cycles": -1}})

    def test_final_eta_after_the_ramp(self):
        # FetchDoubleObstacle's -2 then -5: HGG stopped at the end of cycle 55, ramp over 56..75, -2 for 45 cycles
        m = self._method(eta=-2.0, eta_warmup_cycles=30, eta_after_hgg_stop=0, eta_ramp_cycles=20, eta_final=-5.0,
                         eta_final_after=45)
        assert penalty_is_scheduled(m)
        assert [penalty_eta(m, c, 55) for c in (55, 74, 75, 119, 120, 300)] == [-1.0, pytest.approx(-1.95), -2.0,
                                                                                 -2.0, -5.0, -5.0]
        assert penalty_eta(m, 300, None) == -1.0                        # HGG never stopped: never penalised
        # no ramp: the step to eta is the first cycle at eta
        s = self._method(eta=-2.0, eta_warmup_cycles=10, eta_final=-5.0, eta_final_after=2)
        assert [penalty_eta(s, c, None) for c in (9, 10, 11, 12)] == [-1.0, -2.0, -2.0, -5.0]
        # eta_final_after = 0: straight on to eta_final once eta would be reached
        z = self._method(eta=-2.0, eta_final=-5.0)
        assert penalty_eta(z, 0, None) == -5.0

    @pytest.mark.parametrize("method, match", [
        ({"eta": -1.0, "eta_final": -5.0}, "needs the penalty transform"),
        ({"eta": -2.0, "eta_final": -0.5}, "eta_final must be <= -1"),     # its range before the pair
        ({"eta": -5.0, "eta_final": -2.0}, "eta_final must be <= method.eta"),
        ({"eta": -2.0, "eta_final": -5.0, "eta_final_after": -1}, "eta_final_after must be >= 0"),
    ])
    def test_bad_final_eta_is_refused(self, method, match):
        with pytest.raises(ValueError, match=match):
            parse_config({"method": {"name": "real", **method}})

    def test_final_eta_sets_the_default_q_clip(self):
        from bbhgg.train.builder import make_agent, make_task_env

        cfg = parse_config({"task": {"name": "FetchMovingObstacle"},
                            "method": {"name": "real", "eta": -2.0, "eta_final": -5.0}})
        env = make_task_env(cfg, 1, seed=0)
        try:    # [min(eta, eta_final, -1) / (1 - gamma), 0]: the harsher penalty's returns stay reachable
            assert make_agent(cfg, env).loss.q_min == pytest.approx(-5.0 / (1 - cfg.gamma))
        finally:
            env.close()

    def test_old_checkpoints_stay_resumable(self):
        cfg = parse_config({"method": {"name": "real"}})
        old = cfg.fingerprint()
        del old["method"]["eta_after_hgg_stop"], old["method"]["eta_ramp_cycles"]
        del old["method"]["eta_final"], old["method"]["eta_final_after"]
        assert fingerprints_match(old, cfg.fingerprint())


def _assert_older_checkpoints_resume_at_the_default(task: str, method: dict, field: str, value) -> None:
    """A checkpoint written before ``method.<field>`` existed resumes a run that leaves the field at its default,
    and not one that sets it to ``value``."""
    default = parse_config({"task": {"name": task}, "method": method})
    changed = parse_config({"task": {"name": task}, "method": {**method, field: value}})
    old = changed.fingerprint()
    del old["method"][field]
    assert fingerprints_match(old, default.fingerprint()) and not fingerprints_match(old, changed.fingerprint())


def test_load_one_checkpoint_folder_by_name(tmp_path):
    for step in (3, 7):
        save_checkpoint(tmp_path, step, {"step": step}, tag="best", keep=2)
    state, folder = load_checkpoint(tmp_path, "best-000003")          # an older one than the pointer's
    assert state["step"] == 3 and folder.name == "best-000003"
    (folder / "state.json").write_bytes(b"garbage")
    with pytest.raises(CheckpointError, match="best-000003/state.json: 7 bytes"):   # no silent fallback
        load_checkpoint(tmp_path, "best-000003")
    assert load_checkpoint(tmp_path, "best")[0]["step"] == 7


def test_max_obstacle_distance_reaches_the_envs_transform():
    from bbhgg.train.builder import make_task_env
    from bbhgg.transforms import ObstacleStateExtension

    for cap in (None, 1.0):
        cfg = parse_config({"task": {"name": "FetchMovingObstacle"},
                            "method": {"name": "real", "state_extension": True, "max_obstacle_distance": cap}})
        env = make_task_env(cfg, 1, 0)
        (ext,) = [t for t in env.transform if isinstance(t, ObstacleStateExtension)]
        assert ext.max_distance == cap
        env.close()
    _assert_older_checkpoints_resume_at_the_default("FetchMovingObstacle", {"name": "real", "state_extension": True},
                                                    "max_obstacle_distance", 1.0)
    with pytest.raises(ValueError, match="needs method.state_extension=true"):
        parse_config({"method": {"name": "hgg", "max_obstacle_distance": 1.0}})
    for bad in (0.0, float("inf")):      # refused when parsed, not later by the transform
        with pytest.raises(ValueError, match="max_obstacle_distance must be positive"):
            parse_config({"method": {"name": "real", "state_extension": True, "max_obstacle_distance": bad}})


# --- every field by type and range, one line each (issue 50, point 8) -------------------------------------------
@pytest.mark.parametrize("bad, message", [
    ({"episodes": "abc"}, "episodes must be an int, got 'abc' (str)"),
    ({"gamma": [1]}, "gamma must be a number, got [1] (list)"),
    ({"seed": 1.5}, "seed must be an int, got 1.5 (float)"),
    ({"seed": True}, "seed must be an int, got True (bool)"),            # a bool is no int here
    ({"energy": 1}, "energy must be a bool, got 1 (int)"),
    ({"run_dir": 3}, "run_dir must be a string, got 3 (int)"),
    ({"method": {"hgg_c": "big"}}, "method.hgg_c must be a number, got 'big' (str)"),
    ({"task": {"epochs": 2.5}}, "task.epochs must be an int, got 2.5 (float)"),
    ({"method": "hgg"}, "method must be a mapping of fields"),
    ({"gamma": 1}, "gamma must be in (0, 1)"),
    ({"gamma": 0.0}, "gamma must be in (0, 1)"),
    ({"gamma": float("nan")}, "gamma must be in (0, 1) and finite"),
    ({"explore_eps": 5}, "explore_eps must be in [0, 1], got 5.0"),
    ({"her_ratio": -0.1}, "her_ratio must be in [0, 1]"),
    ({"explore_sigma": -1}, "explore_sigma must be >= 0, got -1.0"),
    ({"warmup_steps": -100}, "warmup_steps must be >= 0, got -100"),
    ({"seed": -1}, "seed must be >= 0"),
    ({"learner": {"tau": 0}}, "learner.tau must be in (0, 1]"),
    ({"learner": {"tau": 1.5}}, "learner.tau must be in (0, 1]"),
    ({"learner": {"lr_actor": 0}}, "learner.lr_actor must be positive, got 0.0"),
    ({"learner": {"lr_critic": -1e-3}}, "learner.lr_critic must be positive"),
    ({"learner": {"policy_delay": 0}}, "learner.policy_delay must be positive"),
    ({"lr_actor": 1e-3}, "unknown ExperimentConfig keys"),          # moved into learner
    ({"keep_best": 0}, "keep_best must be positive"),
    ({"run_dir": ""}, "run_dir must not be empty or blank, got ''"),
    ({"run_dir": "   "}, "run_dir must not be empty or blank"),
    ({"fork_from": ""}, "fork_from must not be empty or blank"),
    ({"method": {"hgg_noise": -0.1}}, "method.hgg_noise must be >= 0"),
    ({"method": {"graph_grid": 1}}, "method.graph_grid must be >= 2"),
    ({"method": {"eta_final_after": -2}}, "method.eta_final_after must be >= 0"),
])
def test_config_fields_are_checked_by_type_and_range(bad, message):
    with pytest.raises(ValueError) as e:
        parse_config(bad)
    assert type(e.value).__name__ == "ConfigError" and message in str(e.value) and "\n" not in str(e.value), str(e.value)


def test_ints_are_floats_and_the_defaults_pass():
    from bbhgg.train.config import ExperimentConfig

    cfg = parse_config({"learner": {"tau": 1}, "gamma": 0.5})
    assert cfg.learner.tau == 1.0 and type(cfg.learner.tau) is float
    assert parse_config(ExperimentConfig().to_dict()).to_dict() == ExperimentConfig().to_dict()


def test_every_range_rule_names_a_field():
    """The range table is the only place a rule is declared: each key is a field of the four configs."""
    from dataclasses import fields

    from bbhgg.train.config import RANGES, ExperimentConfig, LearnerConfig, MethodConfig, TaskConfig

    names = ({f.name for f in fields(ExperimentConfig)} | {f"task.{f.name}" for f in fields(TaskConfig)}
             | {f"method.{f.name}" for f in fields(MethodConfig)} | {f"learner.{f.name}" for f in fields(LearnerConfig)})
    assert set(RANGES) <= names, set(RANGES) - names


def test_overwrite_is_not_in_the_fingerprint():
    assert parse_config({"overwrite": True}).fingerprint() == parse_config({}).fingerprint()


def test_train_refuses_a_bad_config_in_one_line_before_making_the_run_folder(tmp_path):
    import os
    import subprocess
    import sys
    from pathlib import Path

    root = Path(__file__).resolve().parents[2]
    run = tmp_path / "run"
    p = subprocess.run([sys.executable, str(root / "recipes" / "train.py"), "experiment=small", "task=FetchPush",
                        f"run_dir={run}", "gamma=1"], capture_output=True, text=True,
                       env={**os.environ, "MUJOCO_GL": "egl"}, timeout=120)
    lines = (p.stdout + p.stderr).strip().splitlines()
    assert p.returncode == 2 and lines == ["gamma must be in (0, 1) (the discount; q_min's default is eta / "
                                           "(1 - gamma)), got 1.0"], (p.returncode, lines)
    assert not run.exists()
