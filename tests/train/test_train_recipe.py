"""The training recipe end to end on a tiny budget: it trains, logs, checkpoints, resumes, and refuses a foreign checkpoint."""
from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch

from bbhgg.train.checkpoint import load_checkpoint
from bbhgg.train.provenance import read_starts

pytestmark = pytest.mark.slow   # recipes in subprocesses: not in the fast lane (pytest -m "not slow")

ROOT = Path(__file__).resolve().parents[2]
TINY = ["experiment=small", "task=FetchPush", "cycles=2", "episodes=4", "updates_per_episode=2", "warmup_steps=100",
        "eval_episodes=4", "batch_size=32", "buffer_episodes=20", "hidden=32", "threads=1"]


def train(run_dir, *overrides, check=True):
    env = {**os.environ, "MUJOCO_GL": "egl", "PYTHONUNBUFFERED": "1"}
    p = subprocess.run([sys.executable, str(ROOT / "recipes" / "train.py"), *TINY, f"run_dir={run_dir}", *overrides],
                       capture_output=True, text=True, env=env, timeout=300)
    if check and p.returncode != 0:
        raise AssertionError(p.stdout[-3000:] + p.stderr[-3000:])
    return p


@pytest.mark.parametrize("method", ["hgg", "ghgg"])
def test_train_resume_and_refuse(tmp_path, method):
    run = tmp_path / "run"
    m = [f"method={method}"] + (["method.graph_grid=30"] if method == "ghgg" else [])
    p = train(run, *m)
    result = json.loads((run / "result.json").read_text())
    assert result["cycle"] == 2 and result["env_steps"] == 2 * 4 * 50 and result["updates"] > 0
    assert result["energy_starved_at"] is None                       # no energy share: nothing of it logged
    assert not (run / "log/scalars/train/energy_uniform.csv").exists()
    assert (run / "latest").exists() and (run / "best").exists()
    bests = sorted(run.glob("best-[0-9]*"))                         # the newest keep_best (5) are kept, pointed at last
    assert 1 <= len(bests) <= 5 and (run / "best").read_text().strip() == bests[-1].name
    log = run / "log" / "scalars" / "test" / "success.csv"
    assert len(log.read_text().splitlines()) == 2
    per_n = [[float(r.split(",")[1]) for r in (log.parent / f"success_N{k}.csv").read_text().split()] for k in (0, 2, 4)]
    assert all(a <= b <= c for a, b, c in zip(*per_n))               # the tolerance only lets more episodes succeed
    # HGG's goals' distance to the targets, in HGG's own distance (Euclidean for hgg, the graph's for ghgg)
    gd = [float(r.split(",")[1]) for r in (run / "log/scalars/train/hgg_goal_distance.csv").read_text().split()]
    eu = [float(r.split(",")[1]) for r in (run / "log/scalars/train/hgg_goal_to_target.csv").read_text().split()]
    assert len(gd) == 2 and all(d >= e - 1e-6 for d, e in zip(gd, eu))     # a path is never shorter than the line
    if method == "hgg":
        assert gd == pytest.approx(eu, abs=1e-6)
    # resume: one more epoch continues the counters and the curve
    p = train(run, *m, "task.epochs=2")
    assert "resumed from" in p.stdout
    result = json.loads((run / "result.json").read_text())
    assert result["cycle"] == 4 and result["env_steps"] == 4 * 4 * 50
    assert len(log.read_text().splitlines()) == 4
    # another config into the same folder is refused with a clear message
    p = train(run, *m, "seed=5", check=False)
    assert p.returncode != 0 and "checkpoint of another config" in (p.stdout + p.stderr)
    # each start that trained left its machine and versions; the refused one none
    starts = read_starts(run)
    assert [(r["start"], r["cycle"]) for r in starts] == [("new", 0), ("resumed", 2)]
    assert all(r["cpu_capability"] == torch.backends.cpu.get_cpu_capability() for r in starts)
    assert starts[1]["argv"][-1] == "task.epochs=2" and starts[0]["versions"]["torchrl"] is not None


def test_fork_starts_a_new_run_from_a_checkpoint_with_another_config(tmp_path):
    src, fork = tmp_path / "src", tmp_path / "fork"
    train(src, "method=hgg")
    # another config (the exploration's epsilon) from the source's cycle-1 checkpoint folder
    p = train(fork, "method=hgg", f"fork_from={src / 'latest-000001'}", "explore_eps=0.2", "task.epochs=2")
    assert "forked from" in p.stdout and "latest-000001 at cycle 1" in p.stdout
    result = json.loads((fork / "result.json").read_text())
    assert result["cycle"] == 4 and result["env_steps"] == 4 * 4 * 50            # the counters go on
    cfg = json.loads((fork / "config.json").read_text())
    assert cfg["explore_eps"] == 0.2 and cfg["fork_from"].endswith("latest-000001")
    assert [int(r.split(",")[0]) for r in (fork / "log/scalars/test/success.csv").read_text().split()] == [2, 3, 4]
    assert (fork / "best").exists() and not (src / "latest-000004").exists()    # the source is left as it was
    p = train(fork, "method=hgg", f"fork_from={src / 'latest-000001'}", "explore_eps=0.2", "task.epochs=3")
    assert "resumed from" in p.stdout and json.loads((fork / "result.json").read_text())["cycle"] == 6
    assert [(r["start"], r["cycle"]) for r in read_starts(fork)] == [("forked", 1), ("resumed", 4)]
    p = train(tmp_path / "other", "method=hgg", "task=FetchMovingObstacle", f"fork_from={src}", check=False)
    assert p.returncode != 0 and "it is a FetchPush run" in (p.stdout + p.stderr)


def test_unknown_method_is_refused(tmp_path):
    p = train(tmp_path / "x", "method.name=ppo", check=False)
    assert p.returncode != 0 and "unknown method 'ppo'" in (p.stdout + p.stderr)


def test_real_method_evaluate_and_plot(tmp_path, recipe):
    """The Real method trains with its transforms; evaluate.py, plot.py and compare_checkpoints.py read its run folder."""
    run = tmp_path / "runs" / "real" / "seed0"
    train(run, "task=FetchMovingObstacle", "method=real", "method.graph_grid=30", "method.regions_episodes=2",
          "cycles=1")
    cfg = json.loads((run / "config.json").read_text())
    assert cfg["method"]["state_extension"] and cfg["method"]["eta"] == -5.0 and cfg["method"]["eta_warmup_cycles"] == 30
    env = {**os.environ, "MUJOCO_GL": "egl"}
    p = subprocess.run([sys.executable, str(ROOT / "recipes" / "evaluate.py"), f"run_dir={run}", "episodes=3"],
                       capture_output=True, text=True, env=env, timeout=300)
    assert p.returncode == 0, p.stderr[-3000:]
    ev = json.loads((run / "eval-best.json").read_text())
    assert {"success_N0", "success_N2", "success_N4", "contact_steps"} <= set(ev) and ev["episodes"] == 3
    assert ev["success_N0"] <= ev["success_N2"] <= ev["success_N4"] <= ev["success"]
    parts = ("clean", "touched", "untouched", "wrong_goal", "short", "overshot", "missed")
    assert sum(ev["outcomes"][k] for k in parts) == pytest.approx(1.0) and ev["outcomes"]["episodes_goal0"] == 1.0
    assert ev["outcomes"]["clean"] == pytest.approx(ev["success_N0"]) and "outcomes:" in p.stdout
    assert ev["contacts"]["touched_success"]["episodes"] == pytest.approx(ev["outcomes"]["touched"])
    assert set(ev["contacts"]) == {"touched_success", "touched_failure"} and "contacts, touched success" in p.stdout
    cmp = recipe("compare_checkpoints")
    assert cmp.discounted_return(torch.tensor([[-1.0, -1.0, 0.0]]), 0.5).item() == -1.5
    rows = cmp.compare(run, ["best", "latest-000001"], episodes=3)["checkpoints"]   # a pointer, a folder by name
    best, latest = rows["best"], rows["latest-000001"]
    assert best["cycle"] == latest["cycle"] == 1                      # one cycle: the same weights under both tags ...
    for k in ("success", "return", "contact_steps", "collision_steps", "puck_moved_m"):
        assert best[k] == latest[k]                                   # ... on the same episodes
    assert best["critic_q0"] == latest["critic_q0"] and set(best["critic_q0"]) == {"best", "latest-000001"}
    horizon = 100                                                     # FetchMovingObstacle; returns within [eta, 0] per step
    assert -5.0 * (1 - 0.98 ** horizon) / 0.02 <= best["return"] <= 0.0
    out = tmp_path / "figs"
    p = subprocess.run([sys.executable, str(ROOT / "recipes" / "plot.py"), f"runs=[{tmp_path / 'runs'}]", f"out={out}"],
                       capture_output=True, text=True, env=env, timeout=300)
    assert p.returncode == 0, p.stderr[-3000:]
    assert (out / "curves-FetchMovingObstacle.png").stat().st_size > 1000
    assert (out / "bars-FetchMovingObstacle.png").stat().st_size > 1000
    assert (out / "curves-FetchMovingObstacle-train_success.png").stat().st_size > 1000   # extra_metrics' default
    summary = json.loads((out / "summary.json").read_text())
    assert summary["FetchMovingObstacle"]["real"]["seeds"] == 1
    assert summary["FetchMovingObstacle"]["paper_bbox_hgg"]["success_N0"] == [0.8, ">="]   # the marks drawn


def test_eval_every_tests_only_on_its_cycles(tmp_path):
    """``eval_every=2`` over 3 cycles tests after cycles 2 and 3 (the last one always), and trains every cycle."""
    run = tmp_path / "run"
    train(run, "method=her", "cycles=3", "eval_every=2", "device=auto")   # auto: CUDA when there, here the CPU
    scalars = run / "log" / "scalars"
    tested = [int(line.split(",")[0]) for line in (scalars / "test" / "success.csv").read_text().splitlines()]
    trained = (scalars / "train" / "success.csv").read_text().splitlines()
    assert tested == [2, 3] and len(trained) == 3


def test_bbox_hgg_trains_on_encoder_boxes(tmp_path):
    """bbox_hgg builds pixels -> encoder -> slots -> boxes -> extensions, trains, evaluates; missing files are named."""
    import torch

    from bbhgg.perception import BboxEncoder

    enc = BboxEncoder()
    torch.save({"config": enc.cfg.to_dict(), "model": enc.state_dict()}, tmp_path / "enc.pt")
    (tmp_path / "index").mkdir()
    (tmp_path / "index" / "FetchMovingObstacle.json").write_text(json.dumps(
        {"object_slot": 0, "obstacle_slots": [1], "active_slots": [0, 1], "mean_presence": [1.0] * 5,
         "shift": [0.0] * 5, "threshold": 0.8}))
    files = [f"method.encoder={tmp_path / 'enc.pt'}", f"method.index_dir={tmp_path / 'index'}"]
    m = ["method=bbox_hgg", "task=FetchMovingObstacle", "method.graph_grid=30", "method.regions_episodes=2",
         "method.regions_steps=5"]
    run = tmp_path / "run"
    train(run, *m, *files, "cycles=1")
    assert json.loads((run / "result.json").read_text())["cycle"] == 1
    cfg = json.loads((run / "config.json").read_text())
    assert cfg["method"]["boxes"] == "encoder"
    p = subprocess.run([sys.executable, str(ROOT / "recipes" / "evaluate.py"), f"run_dir={run}", "episodes=2"],
                       capture_output=True, text=True, env={**os.environ, "MUJOCO_GL": "egl"}, timeout=300)
    assert p.returncode == 0, p.stdout[-2000:] + p.stderr[-2000:]
    # other weights at the same path: resuming and evaluating are refused (the checkpoint keeps the files' SHA-256)
    torch.manual_seed(1)
    enc = BboxEncoder()
    torch.save({"config": enc.cfg.to_dict(), "model": enc.state_dict()}, tmp_path / "enc.pt")
    p = train(run, *m, *files, "cycles=1", check=False)
    assert p.returncode != 0 and "other perception files (encoder" in (p.stdout + p.stderr)
    p = subprocess.run([sys.executable, str(ROOT / "recipes" / "evaluate.py"), f"run_dir={run}", "episodes=2"],
                       capture_output=True, text=True, env={**os.environ, "MUJOCO_GL": "egl"}, timeout=300)
    assert p.returncode != 0 and "other perception files" in (p.stdout + p.stderr)
    p = train(tmp_path / "run2", *m, f"method.encoder={tmp_path / 'missing.pt'}", files[1], check=False)
    assert p.returncode != 0 and "recipes/train_bbox_encoder.py" in (p.stdout + p.stderr)


def test_eta_warmup_switches_the_penalty(tmp_path):
    """method.eta_warmup_cycles=1: cycle 1 stores collision rewards of -1, cycle 2 of eta; HER sees eta everywhere."""
    import torch

    run = tmp_path / "run"
    train(run, "method=real", "task=FetchMovingObstacle", "method.graph_grid=30", "method.regions_episodes=2",
          "method.regions_steps=5", "method.eta=-5", "method.eta_warmup_cycles=1", "episodes=50",
          "buffer_episodes=100")
    folder = run / (run / "latest").read_text().strip()
    from safetensors.torch import load_file

    meta = json.loads((folder / "replay" / "replay.json").read_text())      # the chunks, in write order
    chunks = [load_file(str(folder / "replay" / c["file"])) for c in sorted(meta["chunks"], key=lambda c: c["start"])]
    n = 2 * 50 * 100
    reward = torch.cat([c["next/reward"] for c in chunks])[:n].reshape(2, -1)
    hit = torch.cat([c["next/collision"] for c in chunks])[:n].reshape(2, -1)
    assert hit[0].any() and hit[1].any(), "no collision in the random-action episodes"
    assert (reward[0][hit[0]] == -1).all() and (reward[1][hit[1]] == -5).all()
    assert json.loads((run / "config.json").read_text())["method"]["eta_warmup_cycles"] == 1


def test_eta_waits_for_hgg_stop(tmp_path):
    """method.eta_after_hgg_stop=1 with a stop rule that fires on the first matched cycle (cycle 1): eta is -1 in
    cycles 0-2 and the penalty from cycle 3; the stop cycle is checkpointed, so a resumed run keeps the schedule."""
    run = tmp_path / "run"
    common = ["method=real", "task=FetchMovingObstacle", "method.graph_grid=30", "method.regions_episodes=2",
              "method.regions_steps=5", "method.eta=-5", "method.eta_warmup_cycles=0", "method.hgg_stop=-1",
              "method.eta_after_hgg_stop=1"]
    train(run, *common, "task.epochs=1")                                  # 2 cycles
    train(run, *common, "task.epochs=3")                                  # resumes at cycle 2
    rows = (run / "log" / "scalars" / "train" / "eta.csv").read_text().split()
    eta = [float(r.split(",")[1]) for r in rows]
    active = [float(r.split(",")[1]) for r in (run / "log" / "scalars" / "train" / "hgg_active.csv").read_text().split()]
    assert active[:2] == [1.0, 0.0], active                                # stopped at the end of cycle 1
    assert eta == [-1.0, -1.0, -1.0, -5.0, -5.0, -5.0], eta


def test_max_cycles_stops_early_with_a_test_and_a_checkpoint_then_resumes(tmp_path):
    """max_cycles=3 of a 4-cycle schedule: the run ends after cycle 3 with its test logged and its checkpoint
    written (a run stopped from outside can lose the last cycle's weights); max_cycles=4 resumes it to the end."""
    run = tmp_path / "run"
    train(run, "method=hgg", "task.epochs=2", "eval_every=2", "max_cycles=3")
    result = json.loads((run / "result.json").read_text())
    assert result["cycle"] == 3 and (run / "latest").read_text().strip() == "latest-000003"
    tested = [int(r.split(",")[0]) for r in (run / "log/scalars/test/success.csv").read_text().split()]
    assert tested == [2, 3]                                  # every 2 cycles, and after the last one
    p = train(run, "method=hgg", "task.epochs=2", "eval_every=2", "max_cycles=4")
    assert "resumed from" in p.stdout
    assert json.loads((run / "result.json").read_text())["cycle"] == 4
    assert [int(r.split(",")[0]) for r in (run / "log/scalars/test/success.csv").read_text().split()] == [2, 3, 4]


def test_the_energy_share_waits_for_starvation_and_survives_a_resume(tmp_path):
    """replay=starved_uniform's mechanism: the uniform share is off until a cycle's new episodes are drawn below
    ``energy_uniform_below`` times their buffer share, then on for good, and a resume keeps the cycle it fired."""
    run = tmp_path / "run"
    share = ["energy_uniform=0.5", "energy_uniform_below=1e9"]     # any ratio is below: fires after cycle 0
    train(run, *share)
    assert json.loads((run / "result.json").read_text())["energy_starved_at"] == 0
    rows = [r.split(",") for r in (run / "log/scalars/train/energy_uniform.csv").read_text().split()]
    assert [(int(c), float(v)) for c, v in rows] == [(1, 0.0), (2, 0.5)]       # cycle 0 at 0, cycle 1 at the share
    p = train(run, *share, "task.epochs=2")
    assert "resumed from" in p.stdout and json.loads((run / "result.json").read_text())["energy_starved_at"] == 0
    rows = [r.split(",") for r in (run / "log/scalars/train/energy_uniform.csv").read_text().split()]
    assert [float(v) for _, v in rows] == [0.0, 0.5, 0.5, 0.5]


def _series(run, key):
    path = run / "log" / "scalars" / f"{key}.csv"
    return [(int(c), float(v)) for c, v in (r.split(",") for r in path.read_text().split())]


@pytest.mark.parametrize("eval_async", [False, True])
def test_average_tests_the_actor_s_average_beside_it_and_trains_exactly_the_same(tmp_path, eval_async):
    """average=five_cycles: the live actor's tests, losses and checkpoints are those of the same run without it
    (here resumed halfway, too); the average's tests are logged under test_average/ at the same cycles, on the same
    episodes, with its own best_average checkpoint, which recipes/evaluate.py restores as the average."""
    common = ["method=hgg", "task.epochs=2", f"eval_async={str(eval_async).lower()}"]
    plain, averaged = tmp_path / "plain", tmp_path / "averaged"
    train(plain, *common)
    train(averaged, *common, "average=five_cycles", "max_cycles=2")
    p = train(averaged, *common, "average=five_cycles")
    assert "resumed from" in p.stdout
    for key in ("test/success", "test/success_N0", "test/final_distance", "loss/loss_actor", "loss/q_pi",
                "train/success"):
        assert _series(plain, key) == _series(averaged, key), key
    live, avg = _series(averaged, "test/success"), _series(averaged, "test_average/success")
    assert [c for c, _ in avg] == [c for c, _ in live] == [1, 2, 3, 4]
    state, _ = load_checkpoint(averaged, "latest")
    assert state["actor_average"]["updates"] == 4 * 4 and state["actor_average"]["horizon"] == 5 * 4
    assert state["counters"]["best_average_success"] == max(v for _, v in avg)
    best, folder = load_checkpoint(averaged, "best_average")
    assert best["tested"] == "average" and "actor_average" in best
    assert best["test"]["success"] == max(v for _, v in avg)
    assert not (plain / "best_average").exists() and "actor_average" not in load_checkpoint(plain, "latest")[0]
    env = {**os.environ, "MUJOCO_GL": "egl"}
    p = subprocess.run([sys.executable, str(ROOT / "recipes" / "evaluate.py"), f"run_dir={averaged}",
                        "tag=best_average", "episodes=3"], capture_output=True, text=True, env=env, timeout=300)
    assert p.returncode == 0, p.stderr[-2000:]
    out = json.loads((averaged / "eval-best_average.json").read_text())
    assert out["actor"] == "average" and out["checkpoint"] == folder.name


def test_a_bfloat16_learner_trains_and_its_starts_record_what_auto_gives(tmp_path):
    """learner.precision=bfloat16: the recipe trains with it and saves it in config.json; every start records
    what precision "auto" gives on its machine (starts.jsonl's fast_dtype); a bad value is refused with one line."""
    run = tmp_path / "run"
    train(run, "method=her", "learner.precision=bfloat16", "max_cycles=1")
    cfg = json.loads((run / "config.json").read_text())
    assert cfg["learner"]["precision"] == "bfloat16"
    assert [s["fast_dtype"] for s in read_starts(run)] in (["bfloat16"], ["float32"])
    losses = (run / "log/scalars/loss/loss_value.csv").read_text().split()
    assert losses and all(float(r.split(",")[1]) == float(r.split(",")[1]) for r in losses)   # logged, not NaN
    p = train(tmp_path / "bad", "method=her", "learner.precision=float16", check=False)
    assert p.returncode == 2 and "precision" in p.stderr
