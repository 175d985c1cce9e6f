"""Policy-only exports (bbhgg.train.shipped): small, no pickle, the actor exactly; a damaged export refused with one
line; recipes/evaluate.py on an export gives the run's own figures; its video; recipes/export_policy.py on a tiny
trained run (slow)."""
from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch
from omegaconf import OmegaConf

from bbhgg.train.builder import make_agent, make_task_env, perception_digest, restore_run
from bbhgg.train.checkpoint import save_checkpoint, write_manifest
from bbhgg.train.config import parse_config
from bbhgg.train.shipped import (AGENTS_DIR, POLICY_FORMAT, PolicyError, export_policy, load_policy,
                                 shipped_agent_dir)

ROOT = Path(__file__).resolve().parents[2]
REAL = {"task": {"name": "FetchMovingObstacle"}, "method": {"name": "real", "state_extension": True, "eta": -5.0},
        "hidden": 32, "depth": 2, "run_dir": "runs/stand-in"}


def stand_in_run(folder: Path, config: dict = REAL, cycle: int = 3) -> Path:
    """A run folder with a ``best`` checkpoint of untrained (seeded, perturbed) networks: what a training writes."""
    cfg = parse_config(config)
    folder.mkdir(parents=True)
    (folder / "config.json").write_text(json.dumps(cfg.to_dict()))
    env = make_task_env(cfg, 1, 0)
    torch.manual_seed(0)
    agent = make_agent(cfg, env)
    env.close()
    with torch.no_grad():                                   # statistics and biases away from their initial values
        agent.normalizer.norm.mean.normal_()
        agent.normalizer.norm.std.uniform_(0.5, 2.0)
        for p in agent.actor.parameters():
            p.add_(0.1 * torch.randn_like(p))
    save_checkpoint(folder, cycle, {"loss": agent.loss.state_dict(), "config": cfg.fingerprint(),
                                    "perception": perception_digest(cfg), "counters": {"cycle": cycle}}, tag="best")
    return folder


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    root = tmp_path_factory.mktemp("shipped")
    run = stand_in_run(root / "run")
    return run, export_policy(run, "best", root / "export", command="python recipes/export_policy.py ...")


def _eval_cfg(**kw):
    return OmegaConf.create({"run_dir": None, "policy": None, "task": None, "tag": "best", "episodes": 2,
                             "tolerances": [0, 2, 4], "eval_seed": None, "seed": None, "video": None,
                             "video_episodes": 3, "video_size": 64, **kw})


def test_export_is_small_pickle_free_and_described(exported):
    run, out = exported
    names = sorted(p.name for p in out.iterdir())
    assert names == ["PROVENANCE.md", "manifest.json", "policy.json", "weights.json", "weights.safetensors"]
    assert sum(p.stat().st_size for p in out.iterdir()) < 200_000       # 32-wide nets; 256 x 3: ~0.6 MB
    for p in out.iterdir():
        head = p.read_bytes()[:2]
        assert not (head[0] == 0x80 and head[1] <= 5), p.name            # no pickle stream anywhere
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["format"] == POLICY_FORMAT and set(manifest["files"]) == set(names) - {"manifest.json"}
    info = json.loads((out / "policy.json").read_text())
    assert info["task"] == "FetchMovingObstacle" and info["method"] == "real"
    assert info["policy_keys"] == ["observation", "desired_goal", "obstacle_features"]
    assert info["source"] == {"run": "runs/stand-in", "checkpoint": "best-000003", "tag": "best", "actor": "live", "cycle": 3,
                              "test": None}
    assert info["perception"] is None and "run_dir" not in info["config"]
    weights = json.loads((out / "weights.json").read_text())
    assert "critic" not in json.dumps(weights) and "target" not in json.dumps(weights)
    text = (out / "PROVENANCE.md").read_text()
    assert "runs/stand-in" in text and "best-000003" in text and "python recipes/export_policy.py" in text


def test_the_actor_round_trips_exactly(exported):
    run, out = exported
    restored = restore_run(run, "best", n_envs=4, seed=5)
    shipped = load_policy(out)
    env = shipped.make_env(4, 5)
    policy = shipped.make_policy(env)
    td_run, td_shipped = restored.env.reset(), env.reset()
    for _ in range(3):                                               # the same inputs, then the same actions
        torch.testing.assert_close(td_run.exclude("action"), td_shipped.exclude("action"), rtol=0, atol=0)
        a, b = restored.agent.policy(td_run)["action"], policy(td_shipped)["action"]
        assert torch.equal(a, b)
        td_run = restored.env.step(td_run)["next"]
        td_shipped = env.step(td_shipped)["next"]
    restored.env.close()
    env.close()
    probe = {"observation": torch.randn(7, 25), "desired_goal": torch.randn(7, 3),
             "obstacle_features": torch.randn(7, policy[0].sizes[2])}
    from tensordict import TensorDict

    a = restored.agent.policy(TensorDict(probe, [7]))["action"]
    assert torch.equal(a, policy(TensorDict(probe, [7]))["action"])


def _copy(out: Path, dst: Path) -> Path:
    import shutil

    shutil.copytree(out, dst)
    return dst


def _damage(folder: Path, how: str) -> str:
    """Damage an export; the name of the file the refusal must name."""
    if how == "flipped":
        data = bytearray((folder / "weights.safetensors").read_bytes())
        data[-3] ^= 0xFF
        (folder / "weights.safetensors").write_bytes(bytes(data))
        return "weights.safetensors"
    if how == "truncated":
        (folder / "policy.json").write_bytes((folder / "policy.json").read_bytes()[:-10])
        return "policy.json"
    if how == "missing":
        (folder / "weights.json").unlink()
        return "weights.json"
    if how == "extra":
        (folder / "notes.txt").write_text("hello")
        return "notes.txt"
    if how == "pickle":
        torch.save({"w": torch.zeros(2)}, folder / "weights.pt")
        return "weights.pt"
    if how == "symlink":
        (folder / "weights.safetensors").rename(folder.parent / "elsewhere")       # outside the export
        (folder / "weights.safetensors").symlink_to(folder.parent / "elsewhere")
        return "weights.safetensors"
    if how == "no_manifest":
        (folder / "manifest.json").unlink()
        return "manifest.json"
    if how == "resealed_nan":                   # a consistent manifest over non-finite weights
        from bbhgg.serialization import read_state, write_state

        w = read_state(folder, "weights")
        w["actor"][next(iter(w["actor"]))][0] = float("nan")
        for n in ("weights.json", "weights.safetensors", "manifest.json"):
            (folder / n).unlink()
        write_state(folder, w, name="weights")
        write_manifest(folder, {"format": POLICY_FORMAT})
        return "weights"
    raise ValueError(how)


@pytest.mark.parametrize("how", ["flipped", "truncated", "missing", "extra", "pickle", "symlink", "no_manifest",
                                 "resealed_nan"])
def test_a_damaged_export_is_refused_with_one_line(exported, tmp_path, how):
    folder = _copy(exported[1], tmp_path / "export")
    name = _damage(folder, how)
    with pytest.raises(PolicyError) as e:
        load_policy(folder)
    text = str(e.value)
    assert name in text and "\n" not in text, text
    if how == "pickle":
        assert "pickle" in text


def test_evaluate_an_export_gives_the_runs_figures(exported, recipe, capsys):
    run, out = exported
    main = recipe("evaluate").main
    by_run = main(_eval_cfg(run_dir=str(run), episodes=3, seed=11))
    by_export = main(_eval_cfg(policy=str(out), episodes=3, eval_seed=11))
    lines = capsys.readouterr().out.strip().splitlines()
    last = json.loads(lines[-1])
    assert {"success", "success_N0", "success_N2", "success_N4", "episodes", "eval_seed", "task", "source"} <= set(last)
    assert last["eval_seed"] == 11 and last["episodes"] == 3 and "best-000003" in last["source"]
    for k in ("success", "success_N0", "success_N2", "success_N4", "contact_steps", "collision_steps",
              "final_distance", "outcomes", "contacts", "checkpoint", "cycle", "task", "method"):
        assert by_run[k] == by_export[k], k
    assert (run / "eval-best.json").exists() and not any(p.name.startswith("eval") for p in out.iterdir())


def test_a_video_of_an_export(exported, recipe, tmp_path, capsys):
    from PIL import Image

    run, out = exported
    video = tmp_path / "v" / "episodes.gif"
    main = recipe("evaluate").main
    result = main(_eval_cfg(policy=str(out), episodes=3, eval_seed=2, video=str(video), video_episodes=2))
    last = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert last["video"] == str(video)
    horizon = 100                                                    # FetchMovingObstacle
    with Image.open(video) as im:
        assert im.n_frames == 2 * (horizon + 1) and im.size == (2 * 64, 64)
    try:
        import imageio.v2 as imageio
    except ImportError:
        imageio = None
    if imageio is not None:
        assert len(imageio.mimread(video, memtest=False)) == 2 * (horizon + 1)
    assert result["episodes"] == 3                                   # the video's episodes are the first tested ones


def test_the_encoders_files_are_checked(tmp_path):
    """A bbox_hgg export keeps the SHA-256 of the encoder and index files; others at the same paths are refused."""
    cfg = {"task": {"name": "FetchMovingObstacle"},
           "method": {"name": "bbox_hgg", "boxes": "encoder", "state_extension": True}, "hidden": 16, "depth": 1}
    run = stand_in_run(tmp_path / "run", cfg)
    out = export_policy(run, "best", tmp_path / "export")
    shipped = load_policy(out)
    assert shipped.info["perception"] == perception_digest(parse_config(cfg)) is not None
    info = json.loads((out / "policy.json").read_text())            # an export made with another encoder
    info["perception"]["encoder"] = "0" * 64
    (out / "policy.json").write_text(json.dumps(info))
    (out / "manifest.json").unlink()
    write_manifest(out, {"format": POLICY_FORMAT})
    with pytest.raises(ValueError, match="other perception files"):
        load_policy(out).make_env(1, 0)


def test_export_refusals(exported, tmp_path):
    run, out = exported
    with pytest.raises(PolicyError, match="exists; give overwrite=true"):
        export_policy(run, "best", out)
    with pytest.raises(PolicyError, match="no run folder"):
        export_policy(tmp_path / "nothing", "best", tmp_path / "x")
    with pytest.raises(PolicyError, match="no 'latest' checkpoint"):
        export_policy(run, "latest", tmp_path / "x")
    (tmp_path / "plain").mkdir()
    with pytest.raises(PolicyError, match="not a policy export"):
        export_policy(run, "best", tmp_path / "plain", overwrite=True)
    again = export_policy(run, "best", _copy(out, tmp_path / "again"), overwrite=True)
    assert load_policy(again).info["source"]["cycle"] == 3
    assert not any(p.name.startswith(".") for p in tmp_path.iterdir())   # nothing left aside


@pytest.mark.parametrize("overrides, message", [
    ({}, "nothing to evaluate"),
    ({"policy": "shipped"}, "policy=shipped needs task=<Task>"),
    ({"policy": "shipped", "task": "FetchNothing"}, "unknown task 'FetchNothing'"),
    ({"policy": "shipped", "task": "FetchPush"}, "no agent is shipped for FetchPush yet"),
    ({"policy": "no/such/export"}, "no policy export at"),
    ({"policy": "EXPORT", "task": "FetchPush"}, "is a FetchMovingObstacle policy, not FetchPush's"),
    ({"policy": "EXPORT", "run_dir": "RUN"}, "give either run_dir"),
    ({"policy": "EXPORT", "eval_seed": 3, "seed": 4}, "eval_seed=3 and seed=4 disagree"),
    ({"policy": "EXPORT", "eval_seed": -1}, "eval_seed must be a non-negative int"),
    ({"policy": "EXPORT", "video": "x.avi"}, "video must name a .gif or an .mp4"),
    ({"policy": "EXPORT", "video": "x.gif", "video_episodes": 0}, "video_episodes must be a positive int"),
    ({"policy": "EXPORT", "video": "x.gif", "video_size": 8}, "video_size must be an int >= 16, got 8"),
    ({"policy": "EXPORT", "video": "x.gif", "video_size": 2048}, "video_size must be at most 1024"),
])
def test_evaluate_shipped_mode_answers_bad_input_with_one_line(exported, recipe, overrides, message):
    run, out = exported
    sub = {"EXPORT": str(out), "RUN": str(run)}
    cfg = _eval_cfg(**{k: sub.get(v, v) if isinstance(v, str) else v for k, v in overrides.items()})
    if (AGENTS_DIR / "FetchPush").exists() and "no agent is shipped" in message:
        pytest.skip("an agent is shipped for FetchPush now")
    with pytest.raises(SystemExit) as e:
        recipe("evaluate").main(cfg)
    text = str(e.value.code)
    assert message in text and "\n" not in text, text


def test_an_mp4_without_imageio_ffmpeg_is_refused_clearly(exported, recipe):
    try:
        import imageio  # noqa: F401
        import imageio_ffmpeg  # noqa: F401
        pytest.skip("imageio-ffmpeg is installed: .mp4 files can be written")
    except ImportError:
        pass
    with pytest.raises(SystemExit) as e:
        recipe("evaluate").main(_eval_cfg(policy=str(exported[1]), video="x.mp4"))
    assert "imageio-ffmpeg" in str(e.value.code) and ".gif" in str(e.value.code)


def test_the_agents_folder_is_package_data():
    text = (ROOT / "pyproject.toml").read_text()
    assert '"agents/*/*.safetensors"' in text and '"agents/*/*.json"' in text and '"agents/*/*.md"' in text
    assert (AGENTS_DIR / "README.md").is_file()


# --- end to end: a tiny trained run, recipes/export_policy.py, recipes/evaluate.py both ways (slow) -------------
TINY = ["experiment=small", "task=FetchMovingObstacle", "method=real", "method.graph_grid=30",
        "method.regions_episodes=2", "cycles=1", "episodes=4", "updates_per_episode=2", "warmup_steps=100",
        "eval_episodes=4", "batch_size=32", "buffer_episodes=20", "hidden=32", "threads=1"]


def _run(*args, check=True):
    env = {**os.environ, "MUJOCO_GL": "egl", "PYTHONUNBUFFERED": "1"}
    p = subprocess.run([sys.executable, *args], capture_output=True, text=True, env=env, timeout=300, cwd=ROOT)
    if check and p.returncode != 0:
        raise AssertionError(p.stdout[-3000:] + p.stderr[-3000:])
    return p


@pytest.mark.slow
def test_train_export_evaluate(tmp_path):
    run, out = tmp_path / "run", tmp_path / "agents" / "FetchMovingObstacle"
    _run("recipes/train.py", *TINY, f"run_dir={run}")
    p = _run("recipes/export_policy.py", f"run_dir={run}", "tag=best", f"out={out}")
    exported = json.loads(p.stdout.strip().splitlines()[-1])
    assert exported["cycle"] == 1 and exported["bytes"] < 200_000
    assert "python recipes/export_policy.py" in (out / "PROVENANCE.md").read_text()
    p = _run("recipes/export_policy.py", f"run_dir={run}", f"out={out}", check=False)
    assert p.returncode != 0 and (p.stdout + p.stderr).strip().splitlines()[-1].endswith("overwrite=true to replace "
                                                                                          "the export there")
    figures = {}
    for mode in (f"run_dir={run}", f"policy={out}"):
        p = _run("recipes/evaluate.py", mode, "episodes=3", "eval_seed=5")
        figures[mode] = json.loads(p.stdout.strip().splitlines()[-1])
    a, b = figures.values()
    assert a["eval_seed"] == b["eval_seed"] == 5 and a["episodes"] == b["episodes"] == 3
    for k in ("success", "success_N0", "success_N2", "success_N4", "contact_steps", "task", "method"):
        assert a[k] == b[k], k
    # the exported actor acts as the checkpoint's on the same inputs
    restored = restore_run(run, "best", n_envs=2, seed=9)
    shipped = load_policy(out)
    env = shipped.make_env(2, 9)
    td = env.reset()
    assert torch.equal(restored.agent.policy(td.clone())["action"], shipped.make_policy(env)(td)["action"])
    restored.env.close()
    env.close()


def test_evaluate_takes_task_on_the_command_line():
    """``task=<Task>`` names a config group of recipes/conf too: hydra must accept it as the evaluate recipe's
    task (the tests above call ``main`` with a made config, which would not see a CLI refusal)."""
    p = _run("recipes/evaluate.py", "task=FetchPush", "policy=shipped", check=False)
    if (AGENTS_DIR / "FetchPush").exists():
        pytest.skip("an agent is shipped for FetchPush now")
    last = (p.stdout + p.stderr).strip().splitlines()[-1]
    assert p.returncode != 0 and last.startswith("no agent is shipped for FetchPush yet"), p.stdout + p.stderr


SHIPPED = sorted(p.parent.name for p in AGENTS_DIR.glob("*/manifest.json"))


@pytest.mark.parametrize("task", SHIPPED)
def test_a_shipped_agent_loads_acts_and_is_listed(task):
    """Every agent in bbhgg/agents/ passes its manifest and perception-digest checks, acts in its task's env, and
    the agents' README names it with its record."""
    shipped = load_policy(shipped_agent_dir(task))
    assert shipped.cfg.task.name == task
    env = shipped.make_env(2, 0)
    td = shipped.make_policy(env)(env.reset())
    assert td["action"].shape == (2, 4) and bool(td["action"].abs().le(1).all())
    env.close()
    assert f"| {task} |" in (AGENTS_DIR / "README.md").read_text()
    assert sum(p.stat().st_size for p in shipped_agent_dir(task).iterdir()) < 5_000_000


@pytest.mark.slow
@pytest.mark.skipif("FetchMovingObstacle" not in SHIPPED, reason="no FetchMovingObstacle agent is shipped")
def test_the_readme_agent_command_crosses_and_records(tmp_path):
    """The README's first command's evaluation, smaller: the shipped FetchMovingObstacle agent succeeds on the
    default evaluation episodes and writes a GIF of one of them."""
    gif = tmp_path / "agent.gif"
    p = _run("recipes/evaluate.py", "task=FetchMovingObstacle", "policy=shipped", "episodes=10", f"video={gif}",
             "video_episodes=1", "video_size=64")
    out = json.loads(p.stdout.strip().splitlines()[-1])
    assert out["episodes"] == 10 and out["eval_seed"] == 20261213 and out["success"] >= 0.8, out
    from PIL import Image
    with Image.open(gif) as im:
        assert im.n_frames >= 50 and im.size == (128, 64)


def test_restore_run_and_export_take_the_actor_the_checkpoint_tested(tmp_path):
    """A best_average checkpoint ("tested": "average") restores and exports the average of the actor; actor=live
    and actor=average choose; a checkpoint without an average refuses actor=average in one line."""
    from bbhgg.train.averaging import ActorAverage
    from bbhgg.train.checkpoint import CheckpointError, load_checkpoint

    run = stand_in_run(tmp_path / "run")
    state, _ = load_checkpoint(run, "best")
    live = restore_run(run, "best", n_envs=1, seed=0)
    assert live.actor == "live"
    avg = ActorAverage(live.agent.actor, horizon=2)
    avg.update()
    with torch.no_grad():
        for p in avg.actor.parameters():
            p.mul_(0.5)
    save_checkpoint(run, 3, {**state, "actor_average": avg.state_dict(), "tested": "average"}, tag="best_average")
    probe = live.env.reset()
    want_live = live.agent.policy(probe.clone())["action"]
    want_avg = avg.policy(live.agent.normalizer)(probe.clone())["action"]
    assert not torch.equal(want_live, want_avg)
    for tag, actor, expected, which in [("best_average", "tested", want_avg, "average"),
                                        ("best_average", "live", want_live, "live"),
                                        ("best_average", "average", want_avg, "average"),
                                        ("best", "tested", want_live, "live")]:
        r = restore_run(run, tag, n_envs=1, seed=0, actor=actor)
        assert r.actor == which and torch.equal(r.agent.policy(probe.clone())["action"], expected), (tag, actor)
        r.env.close()
    with pytest.raises(CheckpointError, match="holds no average of the actor"):
        restore_run(run, "best", n_envs=1, seed=0, actor="average")
    with pytest.raises(ValueError, match="actor must be one of tested, live, average"):
        restore_run(run, "best", n_envs=1, seed=0, actor="target")
    out = export_policy(run, "best_average", tmp_path / "export")
    info = json.loads((out / "policy.json").read_text())
    assert info["source"]["actor"] == "average" and info["source"]["tag"] == "best_average"
    assert "the average actor" in (out / "PROVENANCE.md").read_text()
    shipped = load_policy(out)
    env = shipped.make_env(1, 0)
    assert torch.equal(shipped.make_policy(env)(probe.clone())["action"], want_avg)
    env.close()
    live.env.close()
