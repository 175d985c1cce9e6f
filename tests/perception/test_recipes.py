"""The perception recipes end to end on a tiny dataset: MONet, resume, BboxEncoder (with the mask pass), index inference."""
from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from bbhgg.perception import generate_dataset

pytestmark = pytest.mark.slow   # recipes in subprocesses: not in the fast lane (pytest -m "not slow")

ROOT = Path(__file__).resolve().parents[2]


def run(script: str, *overrides: str, check: bool = True) -> subprocess.CompletedProcess:
    env = {**os.environ, "MUJOCO_GL": "egl", "LP_NUM_THREADS": "0", "PYTHONWARNINGS": "ignore"}
    out = subprocess.run([sys.executable, str(ROOT / "recipes" / script), *overrides], capture_output=True,
                         text=True, env=env, cwd=ROOT, timeout=120)
    if check and out.returncode != 0:
        raise AssertionError(f"{script} failed:\n{out.stdout[-3000:]}\n{out.stderr[-3000:]}")
    return out


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    root = tmp_path_factory.mktemp("recipes")
    generate_dataset(root / "ds", 40, seed=2, size=64, progress=False)
    return root


def test_monet_bbox_index_recipes(tiny):
    ds, m, b = tiny / "ds", tiny / "monet", tiny / "bbox"
    common = [f"dataset={ds}", "holdout=8", "eval_images=8", "log_every=2", "eval_every=2", "ckpt_every=2"]
    run("train_monet.py", *common, f"out={m}", "steps=2", "batch_size=4")
    first = json.loads((m / "summary.json").read_text())
    assert first["steps"] == 2 and (m / "monet.pt").exists() and (m / "checkpoint.pt").exists()
    out = run("train_monet.py", *common, f"out={m}", "steps=4", "batch_size=4")
    assert "resumed from" in out.stdout and "at step 2" in out.stdout
    assert json.loads((m / "summary.json").read_text())["steps"] == 4
    assert (m / "log" / "scalars" / "train" / "loss.csv").exists()
    # another config on the same folder is refused, not silently mixed
    out = run("train_monet.py", *common, f"out={m}", "steps=4", "batch_size=8", check=False)
    assert out.returncode != 0 and "another config" in out.stderr + out.stdout

    run("train_bbox_encoder.py", *common, f"out={b}", f"monet={m / 'monet.pt'}", "n_images=24", "steps=3",
        "batch_size=4", "bg_start=1", "pc_start=2")
    summary = json.loads((b / "summary.json").read_text())
    assert summary["steps"] == 3 and (b / "bbox_encoder.pt").exists()
    meta = json.loads((b / "masks.json").read_text())
    assert meta["done"] == meta["n"] == 24
    # fine-tuning: init= starts from a trained encoder (its SHA-256 in the fingerprint); other sizes are refused
    import torch

    ft = tiny / "bbox_ft"
    run("train_bbox_encoder.py", *common, f"out={ft}", f"monet={m / 'monet.pt'}", "n_images=24", "steps=0",
        f"init={b / 'bbox_encoder.pt'}", "model.bg_weight=0.6")
    start, tuned = (torch.load(f, weights_only=True)["model"] for f in (b / "bbox_encoder.pt", ft / "bbox_encoder.pt"))
    assert all(torch.equal(start[k], tuned[k]) for k in start)
    assert len(json.loads((ft / "config.json").read_text())["fingerprint"]["init_sha"]) == 64
    tuned_summary = json.loads((ft / "summary.json").read_text())       # the start's training time counts too
    assert tuned_summary["init_wall_clock_s"] == summary["wall_clock_s"]
    assert tuned_summary["wall_clock_s_total"] == tuned_summary["wall_clock_s"] + summary["wall_clock_s"]
    out = run("train_bbox_encoder.py", *common, f"out={tiny / 'bbox_ft2'}", f"monet={m / 'monet.pt'}", "n_images=24",
              "steps=1", f"init={b / 'bbox_encoder.pt'}", "model.hidden=64", check=False)
    assert out.returncode != 0 and "not this run's model sizes" in out.stderr + out.stdout
    # a corrupt checkpoint is reported, not trained over
    (b / "checkpoint.pt").write_bytes(b"garbage")
    out = run("train_bbox_encoder.py", *common, f"out={b}", f"monet={m / 'monet.pt'}", "n_images=24", "steps=5",
              "batch_size=4", "bg_start=1", "pc_start=2", check=False)
    assert out.returncode != 0 and "cannot resume" in out.stderr + out.stdout
    # a missing MONet is a clear error
    out = run("train_bbox_encoder.py", *common, f"out={tiny / 'b2'}", f"monet={tiny / 'none.pt'}", "n_images=24",
              check=False)
    assert out.returncode != 0 and "no MONet checkpoint" in out.stderr + out.stdout

    idx = tiny / "idx.json"
    run("index_inference.py", "task=FetchMovingObstacle", f"encoder={b / 'bbox_encoder.pt'}", "episodes=2",
        "steps=3", "threshold=0.0", "regions_episodes=1", f"out={idx}")
    record = json.loads(idx.read_text())
    assert record["object_slot"] in record["object_slots"] and record["object_slot"] not in record["obstacle_slots"]
    grouped = sorted(record["object_slots"] + [s for g in record["obstacle_groups"] for s in g])
    assert grouped == record["active_slots"] == [0, 1, 2, 3, 4]
    assert len(record["regions"]) == len(record["obstacle_groups"])
