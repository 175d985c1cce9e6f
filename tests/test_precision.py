"""Reduced precision by CPU capability: bf16 only where the CPU computes it natively, fp32 elsewhere."""
from __future__ import annotations

import numpy as np
import pytest
import torch
from tensordict import TensorDict

from bbhgg import _precision
from bbhgg._precision import cpu_features, fast_dtype, native_bf16
from bbhgg.hgg import HGGSampler, TrajectoryPool

AVX2_EPYC = {"avx2": True, "avx512_f": False, "avx512_bf16": False, "amx_bf16": False}
SAPPHIRE_RAPIDS = {"avx2": True, "avx512_f": True, "avx512_bf16": True, "amx_bf16": True, "amx_tile": True}
COOPER_LAKE = {"avx2": True, "avx512_f": True, "avx512_bf16": True, "amx_bf16": False}
SKYLAKE_X = {"avx2": True, "avx512_f": True, "avx512_bf16": False, "amx_bf16": False}


def fake_cpu(monkeypatch, machine: str, capability: str, features: dict) -> None:
    monkeypatch.delenv("BBHGG_FAST_DTYPE", raising=False)
    monkeypatch.setattr(_precision.platform, "machine", lambda: machine)
    monkeypatch.setattr(torch.backends.cpu, "get_cpu_capability", lambda: capability)
    monkeypatch.setattr(_precision, "cpu_features", lambda: dict(features))


@pytest.mark.parametrize("machine, capability, features, expected", [
    ("x86_64", "AVX2", AVX2_EPYC, torch.float32),            # this project's AMD EPYC draw: bf16 emulated
    ("x86_64", "AVX512", SKYLAKE_X, torch.float32),          # AVX-512 without its BF16 extension
    ("x86_64", "AVX512", COOPER_LAKE, torch.bfloat16),       # AVX512-BF16
    ("x86_64", "AVX512", SAPPHIRE_RAPIDS, torch.bfloat16),   # AMX-BF16
    ("x86_64", "AVX2", SAPPHIRE_RAPIDS, torch.float32),      # torch dispatching to AVX2 kernels (capability forced)
    ("aarch64", "SVE256", {"sve": True, "bf16": True}, torch.bfloat16),   # e.g. Graviton 3
    ("aarch64", "DEFAULT", {"neon": True, "bf16": False}, torch.float32),
    ("ppc64le", "VSX", {"bf16": True}, torch.float32),
])
def test_fast_dtype_follows_the_cpu(monkeypatch, machine, capability, features, expected):
    fake_cpu(monkeypatch, machine, capability, features)
    assert native_bf16() == (expected == torch.bfloat16)
    assert fast_dtype() == expected


def test_the_environment_overrides_the_choice(monkeypatch):
    fake_cpu(monkeypatch, "x86_64", "AVX2", AVX2_EPYC)
    monkeypatch.setenv("BBHGG_FAST_DTYPE", "bfloat16")
    assert fast_dtype() == torch.bfloat16
    fake_cpu(monkeypatch, "x86_64", "AVX512", SAPPHIRE_RAPIDS)
    monkeypatch.setenv("BBHGG_FAST_DTYPE", "float32")
    assert fast_dtype() == torch.float32
    monkeypatch.setenv("BBHGG_FAST_DTYPE", "half")
    with pytest.raises(ValueError, match="BBHGG_FAST_DTYPE"):
        fast_dtype()


def test_the_real_cpu_is_read_from_torch():
    """The features are torch's view of this CPU, and they agree with /proc/cpuinfo's flags where both exist."""
    features = cpu_features()
    assert features and all(isinstance(v, bool) for v in features.values())
    try:
        with open("/proc/cpuinfo") as f:
            flags = next((line.split(":", 1)[1].split() for line in f if line.startswith("flags")), None)
    except OSError:
        flags = None
    if flags is not None:
        for name in ("avx2", "avx512_bf16", "amx_bf16"):
            if name in features:
                assert features[name] == (name in flags), name
        assert native_bf16() == (torch.backends.cpu.get_cpu_capability().startswith("AVX512")
                                 and ("avx512_bf16" in flags or "amx_bf16" in flags))


def _pool_and_targets():
    rng = np.random.default_rng(5)
    trajs = np.cumsum(rng.normal(0, 0.1, size=(30, 9, 3)), axis=1)
    pool = TrajectoryPool(50, min_motion=0.0)
    pool.extend(torch.as_tensor(trajs, dtype=torch.float32), TensorDict({"observation": torch.zeros(30, 2)}, [30]))
    init = torch.as_tensor(rng.normal(0, 0.05, size=(6, 3)), dtype=torch.float32)
    desired = torch.as_tensor(rng.normal(0, 0.3, size=(6, 3)), dtype=torch.float32)
    return pool, init, desired


def test_the_sampler_takes_its_precision_from_the_cpu(monkeypatch):
    pool, init, desired = _pool_and_targets()
    seen = []
    net = torch.nn.Linear(3, 1)

    def value(td):
        out = net(td["desired_goal"]).squeeze(-1)
        seen.append(out.dtype)
        return -50 * torch.sigmoid(out.float())

    fake_cpu(monkeypatch, "x86_64", "AVX512", SAPPHIRE_RAPIDS)
    assert HGGSampler(pool, value).value_bf16
    HGGSampler(pool, value, noise=0.0).match(init, desired)
    assert seen[-1] == torch.bfloat16
    fake_cpu(monkeypatch, "x86_64", "AVX2", AVX2_EPYC)
    auto = HGGSampler(pool, value, noise=0.0)
    assert not auto.value_bf16
    goals = auto.match(init, desired)
    assert seen[-1] == torch.float32
    # fp32 chosen by the CPU is the old explicit fp32 path, bit for bit
    old = HGGSampler(pool, value, noise=0.0, value_bf16=False)
    assert torch.equal(goals, old.match(init, desired)) and auto.last_cost == old.last_cost
    # an explicit choice wins over the CPU's
    assert HGGSampler(pool, value, value_bf16=True).value_bf16
