"""episode_outcomes: every test episode falls in one outcome, per goal region too; on a real env rollout; in
``evaluate``'s figures (what the training recipe logs per test)."""
from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict
from tensordict.nn import TensorDictModule

from bbhgg.envs import get_task, make_env
from bbhgg.train.evaluate import OUTCOMES, episode_metrics, episode_outcomes, evaluate

CENTRES = [(1.0, 1.0), (1.0, -1.0)]      # two goal regions, as FetchSlideObstacle's corners
PARTS = ("clean", "touched", "untouched", "wrong_goal", "short", "overshot", "missed")


def rollout(start, goal, end, success, contact_steps, horizon=3):
    """A synthetic ``[n, horizon]`` rollout: the puck at ``start``, then at ``end`` from the second step on."""
    n = len(start)
    start, goal, end = (torch.tensor(x, dtype=torch.float32) for x in (start, goal, end))
    ag = torch.cat([start[:, None], end[:, None].expand(n, horizon - 1, 2)], 1)
    contact = torch.zeros(n, horizon, 1, dtype=torch.bool)
    for i, k in enumerate(contact_steps):
        contact[i, :k] = True
    is_success = torch.zeros(n, horizon, 1, dtype=torch.bool)
    is_success[:, -1, 0] = torch.tensor(success)
    return TensorDict({"achieved_goal": ag, "desired_goal": goal[:, None].expand(n, horizon, 2),
                       "next": {"achieved_goal": torch.cat([ag[:, 1:], end[:, None]], 1), "contact": contact,
                                "collision": contact.clone(), "is_success": is_success,
                                "desired_goal": goal[:, None].expand(n, horizon, 2)}}, [n, horizon])


def test_each_episode_falls_in_one_outcome():
    td = rollout(start=[(0, 0)] * 8,
                 goal=[(1, 1), (1, 1), (1, 1), (1, 1), (1, 1), (1, -1), (1, -1), (1, 1)],
                 end=[(1, 1), (1, 1), (0, 0.005), (0.9, -0.8), (0.2, 0.2), (0.9, -0.5), (1, -1), (1.2, 1.1)],
                 success=[True, True, False, False, False, False, True, False],
                 contact_steps=[0, 2, 0, 0, 1, 0, 0, 0])
    out = episode_outcomes(td, CENTRES)
    assert out["clean"] == pytest.approx(2 / 8) and out["touched"] == pytest.approx(1 / 8)
    # (0, 0.005) barely moved; (0.9, -0.8) by the other corner; 20 % of the way; 66 %, not past; past the goal
    for k in ("untouched", "wrong_goal", "short", "missed", "overshot"):
        assert out[k] == pytest.approx(1 / 8), k
    assert sum(out[k] for k in PARTS) == pytest.approx(1.0)
    assert OUTCOMES == PARTS                                          # the names summarize_runs reads
    assert out["episodes_goal0"] == pytest.approx(6 / 8) and out["episodes_goal1"] == pytest.approx(2 / 8)
    assert out["success_goal0"] == pytest.approx(2 / 6) and out["success_goal1"] == pytest.approx(1 / 2)
    # the moved failures end 1.80, 1.13, 0.51 and 0.22 m from their goals (the untouched one is left out);
    # the median of an even count is the lower middle value, as torch's
    assert out["failed_distance"] == pytest.approx(0.26 ** 0.5)
    # the successes agree with the Fig. 9 figures of the same rollout
    m = episode_metrics(td)
    assert out["clean"] == pytest.approx(m["success_N0"])
    assert out["clean"] + out["touched"] == pytest.approx(m["success_N2"]) == pytest.approx(m["success"])


def test_one_goal_region_has_no_wrong_goal_and_an_empty_region_is_none():
    td = rollout(start=[(0, 0)], goal=[(1, 1)], end=[(1, -1)], success=[False], contact_steps=[0])
    one = episode_outcomes(td, CENTRES[:1])
    assert one["wrong_goal"] == 0.0 and one["short"] == 1.0          # as far from its goal as at the start
    two = episode_outcomes(td, CENTRES)
    assert two["wrong_goal"] == 1.0 and two["success_goal0"] == 0.0 and two["success_goal1"] is None


def test_on_a_slide_rollout_without_pushing():
    """The env's rollout keys are what episode_outcomes reads; a still arm leaves the puck untouched."""
    task = get_task("FetchSlideObstacle")
    env = make_env(task, 6, seed=0)
    still = TensorDictModule(lambda obs: torch.zeros(*obs.shape[:-1], 4), in_keys=["observation"], out_keys=["action"])
    td = env.rollout(env.horizon, still)
    env.close()
    out = episode_outcomes(td, task.goal_centres)
    assert out["untouched"] == 1.0 and out["failed_distance"] is None   # no failure moved the puck
    assert out["episodes_goal0"] + out["episodes_goal1"] == pytest.approx(1.0)
    assert 0 < out["episodes_goal0"] < 1                              # six episodes: both corners drawn (seed 0)


def test_evaluate_adds_the_outcomes_only_when_given_the_goal_centres():
    task = get_task("FetchSlideObstacle")
    env = make_env(task, 4, seed=0)
    still = TensorDictModule(lambda obs: torch.zeros(*obs.shape[:-1], 4), in_keys=["observation"], out_keys=["action"])
    plain, with_outcomes = evaluate(env, still), evaluate(env, still, goal_centres=task.goal_centres)
    env.close()
    assert not any(k.startswith("outcome_") for k in plain)
    assert {k for k in with_outcomes if not k.startswith("outcome_")} == set(plain)
    assert sum(with_outcomes[f"outcome_{k}"] for k in OUTCOMES) == pytest.approx(1.0)
    assert with_outcomes["outcome_untouched"] == 1.0 and with_outcomes["outcome_failed_distance"] is None
    assert with_outcomes["outcome_clean"] == with_outcomes["success_N0"] == 0.0
    assert with_outcomes["outcome_episodes_goal0"] + with_outcomes["outcome_episodes_goal1"] == pytest.approx(1.0)


# --- recipes/evaluate.py: every bad input is one line and a non-zero exit (issue 50, point 8) -------------------
def _evaluate_main():
    import importlib.util
    from pathlib import Path

    path = Path(__file__).resolve().parents[2] / "recipes" / "evaluate.py"
    spec = importlib.util.spec_from_file_location("evaluate_recipe", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module.main


def _folder(tmp_path, config):
    run = tmp_path / "run"
    run.mkdir()
    if config is not None:
        (run / "config.json").write_text(config)
    return run


@pytest.mark.parametrize("config, overrides, message", [
    ("absent", {}, "no run folder"),
    (None, {}, "config.json cannot be read"),
    ("{not json", {}, "config.json is not valid JSON"),
    ('{"gamma": 1}', {}, "config.json is not a valid config: gamma must be in (0, 1)"),
    ('{"episodes": "abc"}', {}, "config.json is not a valid config: episodes must be an int, got 'abc' (str)"),
    ('[1, 2]', {}, "config.json is not a valid config: a config is a mapping"),
    ("{}", {}, "no 'best' checkpoint in"),
    ("{}", {"tag": "nonsense"}, "no 'nonsense' checkpoint in"),
    ("{}", {"tag": "../elsewhere"}, "tag must name a pointer"),
    ("{}", {"episodes": 0}, "episodes must be a positive int, got 0"),
    ("{}", {"episodes": "abc"}, "episodes must be a positive int, got 'abc'"),
    ("{}", {"tolerances": 3}, "tolerances must be a list of non-negative ints"),
])
def test_evaluate_answers_bad_input_with_one_line(tmp_path, config, overrides, message):
    from omegaconf import OmegaConf

    run = tmp_path / "run" if config == "absent" else _folder(tmp_path, config)
    before = sorted(p.name for p in run.iterdir()) if run.exists() else None
    cfg = OmegaConf.create({"run_dir": str(run), "tag": "best", "episodes": 4, "tolerances": [0, 2, 4],
                            "seed": 1, **overrides})
    with pytest.raises(SystemExit) as e:
        _evaluate_main()(cfg)
    text = str(e.value.code)
    assert message in text and "\n" not in text, text
    assert (sorted(p.name for p in run.iterdir()) if run.exists() else None) == before     # nothing written


def test_evaluate_cli_refusal_is_one_line_and_creates_no_folder(tmp_path):
    import os
    import subprocess
    import sys
    from pathlib import Path

    root = Path(__file__).resolve().parents[2]
    p = subprocess.run([sys.executable, str(root / "recipes" / "evaluate.py"), f"run_dir={tmp_path / 'missing'}"],
                       capture_output=True, text=True, env={**os.environ, "MUJOCO_GL": "egl"}, timeout=120)
    lines = (p.stdout + p.stderr).strip().splitlines()
    assert p.returncode != 0 and len(lines) == 1 and "no run folder" in lines[0], lines
    assert not (tmp_path / "missing").exists()
