"""Benchmarks that must run on a fresh clone (their figures are docs/benchmarks.md's; only that they run is tested)."""
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent


@pytest.mark.slow
def test_perception_quality_runs_with_the_shipped_encoder_alone(tmp_path):
    """No MONet checkpoint, no dataset (a fresh clone): the shipped encoder is scored, their figures are null."""
    env = {**os.environ, "MUJOCO_GL": "egl", "LP_NUM_THREADS": "0"}
    proc = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "perception_quality.py"), "--quick",
                           "--cache", str(tmp_path / "cache"), "--dataset", str(tmp_path / "no_dataset")],
                          cwd=tmp_path, env=env, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    figures = json.loads(proc.stdout.strip().splitlines()[-1],       # strict JSON: no NaN or Infinity
                         parse_constant=lambda c: pytest.fail(f"{c} in the JSON line"))
    assert figures["encoder"] == "shipped" and figures["ari"] is None and figures["dataset_iou"] is None
    assert 0.5 < figures["iou"] <= 1.0 and figures["encoder_ms_per_frame"] > 0
    assert figures["index_inference_runs"].endswith("/4")


def _last_json(args, tmp_path):
    env = {**os.environ, "MUJOCO_GL": "egl", "LP_NUM_THREADS": "0"}
    proc = subprocess.run([sys.executable, *map(str, args)], cwd=tmp_path, env=env, capture_output=True, text=True,
                          timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return json.loads(proc.stdout.strip().splitlines()[-1])


def test_env_throughput_runs_at_sizes_other_than_the_headlines(tmp_path):
    """A smoke run at one small size gives its ratio as the headline (it stopped on a missing n = 32 before)."""
    out = _last_json([ROOT / "benchmarks" / "env_throughput.py", "--quick", "--tasks", "FetchPush", "--sizes", "2"],
                     tmp_path)
    assert out["env_vs_batch_step_task"] == "FetchPush/n2" and out["env_vs_batch_step"] > 0
    assert out["machine"]["torch_cpu_capability"]


def test_encoder_cost_compares_conv_chunks_and_checks_their_outputs(tmp_path):
    out = _last_json([ROOT / "benchmarks" / "encoder_cost.py", ROOT / "bbhgg" / "perception" / "assets" / "bbox_encoder.pt",
                      "--n-envs", "6", "--chunks", "0", "4", "--rounds", "2", "--repeats", "1"], tmp_path)
    (speedups,) = out["chunk_speedup"].values()
    assert set(speedups) == {"4"} and speedups["4"] > 0 and out["threads"] == 1


def test_learner_throughput_counts_the_products_of_an_update(tmp_path):
    """The FLOP counter behind ``update_share_of_gemm``: a linear layer's forward and backward products exactly."""
    import importlib.util

    import torch
    spec = importlib.util.spec_from_file_location("learner_throughput", ROOT / "benchmarks" / "learner_throughput.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    layer, x = torch.nn.Linear(8, 4), torch.randn(3, 8, requires_grad=True)
    with module.ProductFlops() as counter:
        layer(x).sum().backward()
    assert counter.flops == 3 * (2 * 3 * 8 * 4)          # forward, the input's gradient, the weight's gradient
    out = _last_json([ROOT / "benchmarks" / "learner_throughput.py", "--updates", "3", "--rounds", "1"], tmp_path)
    assert out["update_flops"] > 100e6 and 0 < out["update_share_of_gemm"] and out["gemm_gflops_large"] > 0


@pytest.mark.slow
def test_cycle_cost_compares_a_revision_with_head_and_gives_the_steady_cycle(tmp_path):
    """--ref HEAD through its temporary worktree, a tiny state-only config: both sides timed, the ratio near 1 is
    not asserted (the host's noise), the steady cycle is the plain one less the final test's extra wait."""
    out = _last_json([ROOT / "benchmarks" / "cycle_cost.py", "--ref", "HEAD", "--cycles", "1", "--",
                      "task=FetchPush", "method=her", "episodes=2", "updates_per_episode=2", "eval_episodes=2",
                      "eval_every=1", "eval_async=true", "threads=1"], tmp_path)
    for side in ("ref", "head"):
        plain, steady = out[f"{side}_seconds_per_cycle"], out[f"{side}_steady_seconds_per_cycle"]
        assert 0 < steady <= plain
        assert set(out["stages"][side]) == {"physics", "render", "encoder", "transforms", "updates", "hgg", "test",
                                            "checkpoint", "other"}
        assert out["stages"][side]["render"] == 0.0 and out["stages"][side]["updates"] > 0
    assert out["cycle_time_ratio_vs_ref"] == pytest.approx(out["head_seconds_per_cycle"] / out["ref_seconds_per_cycle"])
    assert out["steady_cycle_time_ratio_vs_ref"] > 0 and out["machine"]["torch_cpu_capability"]
    worktrees = subprocess.run(["git", "-C", str(ROOT), "worktree", "list"], capture_output=True, text=True).stdout
    assert "cycle_cost_" not in worktrees            # the ref's temporary worktree is removed afterwards


def test_render_cost_compares_the_renderers_frame_by_frame(tmp_path):
    out = _last_json([ROOT / "benchmarks" / "render_cost.py", "--tasks", "FetchPush", "--envs", "2", "--steps", "2",
                      "--rounds", "1"], tmp_path)
    assert out["identical_frames"] is True and out["render_speedup"] > 0
    assert out["results"]["FetchPush"]["model_buffer"] == [1024, 1024]
