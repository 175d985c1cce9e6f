"""The GPU path (``device=cuda``): the BboxEncoder and the acting policy on the GPU, the envs and their outputs on
the CPU. The tests marked ``cuda`` skip without a CUDA device; the others check the same plumbing on the CPU."""
from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch
from tensordict import TensorDict
from tensordict.nn import TensorDictSequential
from torchrl.envs import TransformedEnv
from torchrl.modules import AdditiveGaussianModule

from bbhgg.envs import make_env
from bbhgg.modules import InputNormalizer, PolicyOnDevice, make_actor_critic
from bbhgg.perception import load_bbox_encoder
from bbhgg.perception.shipped import SHIPPED_ENCODER
from bbhgg.train.builder import make_task_env
from bbhgg.train.config import parse_config
from bbhgg.transforms import BboxEncoderTransform

ROOT = Path(__file__).resolve().parents[2]


def _pixels(n=4, steps=3, seed=0):
    """Frames of a random-action rollout of FetchMovingObstacle: ``[n * (steps + 1), H, W, 3]`` uint8."""
    env = make_env("FetchMovingObstacle", n, from_pixels=True, seed=seed)
    td = env.rollout(steps, break_when_any_done=False)
    env.close()
    return torch.cat([td["pixels"][:, :1], td["next", "pixels"]], 1).flatten(0, 1)


def _policy(seed=0):
    torch.manual_seed(seed)
    norm = InputNormalizer(["observation", "desired_goal"], [25, 3])
    norm.update(TensorDict({"observation": torch.randn(64, 25) * 2 + 1, "desired_goal": torch.randn(64, 3)}, [64]))
    policy, _, _ = make_actor_critic(norm, 4, hidden=64)
    return policy


def _obs(n=16, seed=1):
    g = torch.Generator().manual_seed(seed)
    return TensorDict({"observation": torch.randn(n, 25, generator=g), "desired_goal": torch.randn(n, 3, generator=g)},
                      [n])


def test_encoder_device_survives_the_env_moving_the_transform():
    """``TransformedEnv`` moves its transforms to the env's device; an encoder given a device stays there."""
    t = BboxEncoderTransform(load_bbox_encoder(SHIPPED_ENCODER), device="cpu")
    assert t.encoder_device == torch.device("cpu")
    t.to("cpu")
    assert next(t.encoder.parameters()).device == torch.device("cpu")
    env = TransformedEnv(make_env("FetchMovingObstacle", 2, from_pixels=True, seed=0), t)
    td = env.rollout(2)
    assert td["slot_boxes"].device == torch.device("cpu") and td["slot_boxes"].shape == (2, 2, 5, 4)
    env.close()


def test_make_task_env_puts_the_encoder_on_the_device():
    cfg = parse_config({"task": {"name": "FetchMovingObstacle"}, "method": {"name": "bbox_hgg", "boxes": "encoder",
                                                                           "state_extension": True, "eta": -5.0}})
    env = make_task_env(cfg, 2, 0, device="cpu")
    enc = [t for t in env.transform.modules() if isinstance(t, BboxEncoderTransform)]
    assert len(enc) == 1 and enc[0].encoder_device == torch.device("cpu")
    env.close()
    env = make_task_env(cfg, 2, 0)                # default: no device pinned, the encoder moves with the env
    assert [t for t in env.transform.modules() if isinstance(t, BboxEncoderTransform)][0].encoder_device is None
    env.close()


def test_policy_on_device_on_the_cpu_is_the_policy():
    policy = _policy()
    acting = PolicyOnDevice(policy, "cpu")
    assert acting.device == torch.device("cpu") and acting.out_keys == policy.out_keys
    a = acting(_obs())["action"]
    torch.testing.assert_close(a, policy(_obs())["action"], atol=0, rtol=0)
    assert list(acting.state_dict()) == list(policy.state_dict())     # same keys: weights load either way
    other = _policy(seed=5)
    acting.load_state_dict(other.state_dict())
    torch.testing.assert_close(acting(_obs())["action"], other(_obs())["action"], atol=0, rtol=0)


@pytest.mark.cuda
def test_encoder_on_cuda_gives_the_cpu_boxes():
    pixels = _pixels()
    cpu = BboxEncoderTransform(load_bbox_encoder(SHIPPED_ENCODER))
    gpu = BboxEncoderTransform(load_bbox_encoder(SHIPPED_ENCODER), device="cuda")
    boxes_c, pres_c = cpu.encode(pixels)
    boxes_g, pres_g = gpu.encode(pixels)
    assert boxes_g.device == torch.device("cpu") and next(gpu.encoder.parameters()).is_cuda
    torch.testing.assert_close(boxes_g, boxes_c, atol=1e-5, rtol=0)
    torch.testing.assert_close(pres_g, pres_c, atol=1e-5, rtol=0)


@pytest.mark.cuda
def test_env_with_the_encoder_on_cuda_keeps_its_outputs_on_the_cpu():
    cfg = parse_config({"task": {"name": "FetchMovingObstacle"}, "method": {"name": "bbox_hgg", "boxes": "encoder",
                                                                           "state_extension": True, "eta": -5.0}})
    envs = {dev: make_task_env(cfg, 3, 0, device=dev) for dev in ("cpu", "cuda")}
    tds = {}
    for dev, env in envs.items():
        torch.manual_seed(0)
        enc = [t for t in env.transform.modules() if isinstance(t, BboxEncoderTransform)][0]
        assert next(enc.encoder.parameters()).device.type == dev
        tds[dev] = env.rollout(4, break_when_any_done=False)
        env.close()
    for key in ("slot_boxes", "obstacle_boxes", "obstacle_features"):
        assert tds["cuda"][key].device == torch.device("cpu")
        torch.testing.assert_close(tds["cuda"][key], tds["cpu"][key], atol=1e-5, rtol=0)


@pytest.mark.cuda
def test_policy_on_cuda_acts_like_on_the_cpu():
    policy = _policy()
    ref = policy(_obs())["action"]
    acting = PolicyOnDevice(_policy().to("cuda"))          # the same weights, on the GPU
    assert acting.device.type == "cuda"
    td = acting(_obs())
    assert td["action"].device == torch.device("cpu") and td["policy_input"].device == torch.device("cpu")
    torch.testing.assert_close(td["action"], ref, atol=1e-5, rtol=0)
    # with exploration noise from the CPU's generator, as the recipe's explore module
    env = make_env("FetchMovingObstacle", 2, seed=0)
    spec = env.action_spec_unbatched
    outs = []
    for p in (policy, acting):
        torch.manual_seed(3)
        outs.append(TensorDictSequential(p, AdditiveGaussianModule(spec, sigma_init=0.2, sigma_end=0.2))(_obs())["action"])
    torch.testing.assert_close(outs[1], outs[0], atol=1e-5, rtol=0)
    env.close()


@pytest.mark.cuda
@pytest.mark.slow
def test_two_cycles_of_training_on_cuda(tmp_path):
    """A tiny bbox_hgg run (pixels, the encoder) with ``device=cuda``: it trains, tests (the live actor and its
    average, in process) and checkpoints."""
    run = tmp_path / "run"
    env = {**os.environ, "MUJOCO_GL": "egl", "PYTHONUNBUFFERED": "1"}
    cmd = [sys.executable, str(ROOT / "recipes" / "train.py"), "experiment=small", "task=FetchMovingObstacle",
           "method=bbox_hgg", "method.graph_grid=30", "method.regions_episodes=2", "method.regions_steps=5",
           "cycles=2", "episodes=4", "updates_per_episode=2", "warmup_steps=100", "eval_episodes=4", "batch_size=32",
           "buffer_episodes=20", "hidden=32", "threads=1", "device=cuda", "average=five_cycles", f"run_dir={run}"]
    p = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=480)
    assert p.returncode == 0, p.stdout[-3000:] + p.stderr[-3000:]
    result = json.loads((run / "result.json").read_text())
    assert result["cycle"] == 2 and result["updates"] > 0
    assert (run / "latest").exists() and (run / "best_average").exists()
