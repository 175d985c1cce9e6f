"""Time of one HGG matching: pool 1000 x (T + 1) points, K = 50 targets, Euclidean and graph distance.

One matching = the value term ``V(s_0 || ag_t)`` of the current critic for all 1000 x 101 pool points (one batched
actor + critic call through the input normaliser), the distance of every point to every target (one look-up),
the min over t, and the exact assignment (``scipy.optimize.linear_sum_assignment`` on 50 x 1000). The graph
variant uses the default 100 x 100 grid over the FetchMovingCom field with its two static walls; its one-off
all-pairs build is reported separately (it happens once per run, not per cycle).

The value term runs in the precision :func:`bbhgg._precision.fast_dtype` picks for this CPU (bf16 only where it
is native); the same matching with bf16 forced (the default before that choice) is timed interleaved with it,
round by round (``*_bf16_seconds``, ``graph_speedup_vs_bf16``).

    python benchmarks/hgg_cycle.py [--threads 2] [--repeat 5]
"""
from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))

import torch  # noqa: E402
from _common import emit, machine  # noqa: E402
from tensordict import TensorDict  # noqa: E402

from bbhgg.graph import GridDistance  # noqa: E402
from bbhgg.hgg import HGGSampler, TrajectoryPool  # noqa: E402
from bbhgg.modules import InputNormalizer, make_actor_critic  # noqa: E402
from bbhgg.objectives import HERDDPGLoss  # noqa: E402

POOL, T, K = 1000, 100, 50


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--repeat", type=int, default=5)
    args = p.parse_args()
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    norm = InputNormalizer(["observation", "desired_goal"], [25, 3])
    _, actor, critic = make_actor_critic(norm, 4)
    loss = HERDDPGLoss(actor, critic, norm)
    pool = TrajectoryPool(POOL)
    start = torch.tensor([1.10, 0.65, 0.42])
    steps = torch.randn(POOL, T, 3) * torch.tensor([0.01, 0.01, 0.0])
    ag = torch.cat([start.expand(POOL, 1, 3), start + torch.cumsum(steps, 1)], 1)
    ag[:, -1, 0] = ag[:, 0, 0] + 0.05 + ag[:, -1, 0].abs()  # every trajectory moved
    pool.extend(ag, TensorDict({"observation": torch.randn(POOL, 25)}, [POOL]))
    init = start + torch.randn(K, 3) * torch.tensor([0.02, 0.02, 0.0])
    desired = torch.tensor([1.40, 0.70, 0.42]) + torch.randn(K, 3) * torch.tensor([0.03, 0.03, 0.0])
    value_fn = lambda td: loss.value(norm.normalize(td)).squeeze(-1)  # noqa: E731

    walls = torch.tensor([[1.30, 0.51, 0.30, 0.02], [1.185, 0.68, 0.02, 0.15]])
    t0 = time.perf_counter()
    graph = GridDistance((1.3, 0.75), (0.25, 0.25), walls, grid_size=100).build()
    build_s = time.perf_counter() - t0

    out = {}
    for name, dist in (("euclidean", None), ("graph", graph)):
        s = HGGSampler(pool, value_fn, distance=dist, noise=0.0, value_range=(loss.q_min, loss.q_max))
        forced = HGGSampler(pool, value_fn, distance=dist, noise=0.0, value_range=(loss.q_min, loss.q_max),
                            value_bf16=True)
        s.match(init, desired), forced.match(init, desired)  # warm-up
        times, bf16_times = [], []
        for _ in range(args.repeat):  # interleaved: the chosen precision, then bf16 forced
            for sampler, into in ((s, times), (forced, bf16_times)):
                t0 = time.perf_counter()
                sampler.match(init, desired)
                into.append(time.perf_counter() - t0)
        out[name] = statistics.median(times)
        out[name + "_bf16"] = statistics.median(bf16_times)
        out[name + "_value_fraction"] = s.last_value_fraction
        ref = HGGSampler(pool, value_fn, distance=dist, noise=0.0)  # V at every point: the same goals
        assert torch.equal(ref.match(init, desired), s.match(init, desired))
        print(f"{name:10s} matching {out[name]:.3f} s ({'bf16' if s.value_bf16 else 'fp32'} value term; bf16 "
              f"forced: {out[name + '_bf16']:.3f} s; medians of {args.repeat}; V evaluated on "
              f"{100 * s.last_value_fraction:.0f} % of the points, same goals as on all)", flush=True)
    t0 = time.perf_counter()
    inputs = pool.init[:, None].expand(POOL, T + 1).clone()
    inputs.set("desired_goal", pool.achieved.float())
    with torch.no_grad():
        value_fn(inputs.reshape(-1))
    value_s = time.perf_counter() - t0
    print(f"of which the batched critic call on {POOL * (T + 1)} points: {value_s:.3f} s; graph build {build_s:.1f} s")
    emit({"benchmark": "hgg_cycle", "pool": POOL, "points_per_trajectory": T + 1, "K": K, "threads": args.threads,
          "euclidean_seconds": out["euclidean"], "graph_seconds": out["graph"], "value_call_seconds": value_s,
          "value_bf16": s.value_bf16, "euclidean_bf16_seconds": out["euclidean_bf16"],
          "graph_bf16_seconds": out["graph_bf16"], "graph_speedup_vs_bf16": out["graph_bf16"] / out["graph"],
          "euclidean_value_fraction": out["euclidean_value_fraction"], "graph_value_fraction": out["graph_value_fraction"],
          "graph_build_seconds": build_s, "graph_matrix_mb": graph.nbytes / 2**20, "machine": machine()})


if __name__ == "__main__":
    main()
