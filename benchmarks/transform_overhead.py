"""Cost of the state extension and the collision reward on env steps, at n_envs = 32.

For FetchMovingObstacle and FetchMovingCom, four variants are timed round-robin in the same run (so they share
the host's speed; the machine may be shared):

* ``bare``: ``FetchObstacleEnv.step``;
* ``wrapped``: ``TransformedEnv(env)`` with no transform (what the TorchRL wrapper alone costs);
* ``transformed``: ``TransformedEnv(env, Compose(ObstacleStateExtension(), CollisionPenaltyReward(eta)))``;
* ``transforms_alone``: the Compose's ``_step`` on a stored step output, nothing else (a direct measurement,
  free of the env's noise).

Each round times every variant once over a few steps (``_common.interleaved`` with one round, the order rotated
from round to round). Per task it reports the median ms per batched step (32 envs) and:

* ``overhead_fraction``: what the transforms add to a step, over the step's own physics, measured inside the
  steps: per round, ``(step - base _step) / base _step`` of the ``transformed`` env (a clock around its
  ``step`` call and one around its base env's ``_step``) minus the same of the ``wrapped`` env (TorchRL's
  ``TransformedEnv`` alone), median over rounds. Both terms are ratios within the same steps, so the host's
  speed cancels (the end-to-end estimate below does not: it compares different steps);
* ``end_to_end_fraction``: the median over rounds of ``transformed / bare - 1`` (paired within a round);
  ``overhead_fraction_of_medians`` and ``overhead_fraction_of_minima`` are the same from the two medians and
  from the two fastest rounds;
* ``wrapper_fraction``: the same for ``wrapped``;
* ``transforms_alone_fraction``: ``transforms_alone / bare``, the transforms' own cost with warm caches;
* ``transforms_in_step_fraction``: the mean time spent in the Compose's ``_step`` during the ``transformed``
  variant's steps (a clock around it), over ``bare``: the transforms' cost where they really run, right after
  the MuJoCo step (cold caches, the step's worker threads winding down), typically 2-3x the warm cost.

The last JSON line's ``overhead_fraction`` is the worse task's (target <= 0.03).

    MUJOCO_GL=egl LP_NUM_THREADS=0 python benchmarks/transform_overhead.py [--quick]
"""
from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("LP_NUM_THREADS", "0")
sys.path.insert(0, str(Path(__file__).parent))

import torch  # noqa: E402
from _common import emit, interleaved, machine  # noqa: E402
from torchrl.envs import Compose, TransformedEnv  # noqa: E402

from bbhgg.envs import make_env  # noqa: E402
from bbhgg.transforms import CollisionPenaltyReward, ObstacleStateExtension  # noqa: E402

TASKS = ("FetchMovingObstacle", "FetchMovingCom")


def bench(task: str, n: int, steps: int, rounds: int) -> dict:
    envs = {
        "bare": make_env(task, n, seed=0),
        "wrapped": TransformedEnv(make_env(task, n, seed=0)),
        "transformed": TransformedEnv(make_env(task, n, seed=0),
                                      Compose(ObstacleStateExtension(), CollisionPenaltyReward(eta=-3.0))),
    }
    gen = torch.Generator().manual_seed(0)
    actions = [torch.rand(n, 4, generator=gen) * 2 - 1 for _ in range(64)]
    state = {k: e.reset() for k, e in envs.items()}
    counter = {k: 0 for k in envs}

    # clocks inside every step: the whole ``step`` call and, in it, the base env's own ``_step`` (the physics
    # and the observation), so each variant's overhead over its physics is measured within the same steps
    clocks = {k: {"outer": 0.0, "inner": 0.0} for k in envs}
    for key in ("wrapped", "transformed"):
        base = envs[key].base_env
        base_step = base._step

        def clocked_base(td, _f=base_step, _c=clocks[key]):
            t0 = time.perf_counter()
            out = _f(td)
            _c["inner"] += time.perf_counter() - t0
            return out

        base._step = clocked_base

    def make_step(key):
        e = envs[key]
        c = clocks[key]

        def run():
            td = state[key]
            for _ in range(steps):
                i = counter[key] = (counter[key] + 1) % 64
                t0 = time.perf_counter()
                td = e.step(td.set("action", actions[i]))["next"]
                c["outer"] += time.perf_counter() - t0
                if bool(td["done"][0]):  # fixed horizon: all envs end together
                    td = e.reset()
            state[key] = td
        return run

    # the transforms' own time inside the transformed env's steps (a clock around the Compose's ``_step``)
    t = envs["transformed"].transform
    inside = {"s": 0.0, "n": 0}
    compose_step = t._step

    def clocked_step(tensordict, next_tensordict):
        t0 = time.perf_counter()
        out = compose_step(tensordict, next_tensordict)
        inside["s"] += time.perf_counter() - t0
        inside["n"] += 1
        return out

    t._step = clocked_step
    # the transforms alone, on a stored step (their state is sized by the env's reset above)
    root = envs["transformed"].reset()
    nxt = envs["transformed"].base_env.step(root.clone().set("action", actions[0]))["next"]

    def transforms_alone():
        for _ in range(steps):
            compose_step(root, nxt)

    variants = {k: make_step(k) for k in envs}
    variants["transforms_alone"] = transforms_alone
    names = list(variants)
    samples = {k: [] for k in names}
    beyond = {"wrapped": [], "transformed": []}   # per round: (step - base _step) / base _step
    for r in range(rounds):  # one round at a time, the order rotated, so no variant always runs first
        order = names[r % len(names):] + names[:r % len(names)]
        for c in clocks.values():
            c["outer"] = c["inner"] = 0.0
        for k, v in interleaved({k: variants[k] for k in order}, repeat=1, rounds=1).items():
            samples[k].append(v)
        for k in beyond:
            beyond[k].append(clocks[k]["outer"] / clocks[k]["inner"] - 1.0)
    for e in envs.values():
        e.close()
    ms = {k: 1000 * statistics.median(v) / steps for k, v in samples.items()}
    paired = lambda a, b: statistics.median(x / y - 1.0 for x, y in zip(samples[a], samples[b]))  # noqa: E731
    return {
        "ms_per_step": {k: round(v, 4) for k, v in ms.items()},
        "overhead_fraction": statistics.median(t - w for t, w in zip(beyond["transformed"], beyond["wrapped"])),
        "transformed_beyond_physics": statistics.median(beyond["transformed"]),
        "wrapped_beyond_physics": statistics.median(beyond["wrapped"]),
        "end_to_end_fraction": paired("transformed", "bare"),
        "overhead_fraction_of_medians": (ms["transformed"] - ms["bare"]) / ms["bare"],
        "overhead_fraction_of_minima": min(samples["transformed"]) / min(samples["bare"]) - 1.0,
        "wrapper_fraction": paired("wrapped", "bare"),
        "transforms_alone_fraction": ms["transforms_alone"] / ms["bare"],
        "transforms_in_step_ms": 1000 * inside["s"] / inside["n"],
        "transforms_in_step_fraction": 1000 * inside["s"] / inside["n"] / ms["bare"],
    }


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("--quick", action="store_true", help="fewer steps and rounds (smoke run)")
    p.add_argument("--n-envs", type=int, default=32)
    args = p.parse_args()
    torch.set_num_threads(1)
    steps, rounds = (5, 8) if args.quick else (5, 60)
    results = {}
    print(f"{'task':22s} {'bare ms':>8s} {'wrapped':>8s} {'transf.':>8s} {'alone':>8s} {'in-step':>8s} "
          f"{'overhead':>9s} {'end2end':>8s} {'wrapper':>8s} {'alone/bare':>10s} {'in-step/bare':>12s}")
    for task in TASKS:
        r = bench(task, args.n_envs, steps, rounds)
        results[task] = r
        m = r["ms_per_step"]
        print(f"{task:22s} {m['bare']:8.3f} {m['wrapped']:8.3f} {m['transformed']:8.3f} {m['transforms_alone']:8.3f} "
              f"{r['transforms_in_step_ms']:8.3f} {r['overhead_fraction']:9.4f} {r['end_to_end_fraction']:8.4f} "
              f"{r['wrapper_fraction']:8.4f} "
              f"{r['transforms_alone_fraction']:10.4f} {r['transforms_in_step_fraction']:12.4f}", flush=True)
    worst = max(results, key=lambda k: results[k]["overhead_fraction"])
    emit({
        "benchmark": "transform_overhead",
        "n_envs": args.n_envs,
        "overhead_fraction": round(results[worst]["overhead_fraction"], 5),
        "overhead_task": worst,
        "target": 0.03,
        "results": {k: {kk: (round(vv, 5) if isinstance(vv, float) else vv) for kk, vv in v.items()}
                    for k, v in results.items()},
        "machine": machine(),
    })


if __name__ == "__main__":
    main()
