"""Wall-clock per training cycle with the tests here (``eval_async=false``) and in a worker process
(``eval_async=true``), the same run otherwise, one after the other in one invocation.

Each variant is ``recipes/train.py`` on the paper's schedule (50 episodes, 1 000 updates and a test of 100
episodes per cycle) for ``--cycles`` cycles with updates from the first cycle on (``warmup_steps=0``), so every
cycle costs what a cycle after the warm-up costs; ``eval_every`` as in the results' runs (2) unless given.
Figures from the runs' own CSV logs: seconds per cycle in the steady state (wall-clock from the end of the first
cycle, start-up, to the end of the last but one: the last cycle waits for its test in the async variant), and the
share of those cycles the learner spent in (or waiting for) the tests.

``speedup`` = sync seconds per cycle / async seconds per cycle (the target that matters: a FetchMovingObstacle
Bbox-HGG run to its best checkpoint in <= 60 min on 2 cores, issue 6). Only meaningful on an otherwise idle
machine: with no free core, the worker's tests take the learner's CPU.

    MUJOCO_GL=egl LP_NUM_THREADS=0 python benchmarks/async_eval.py [--task FetchMovingObstacle] [--method bbox_hgg]
"""
from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))
from _common import emit, machine  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


def _csv(run: Path, name: str) -> dict[int, float]:
    rows = (run / "log" / "scalars" / f"{name}.csv").read_text().split()
    return {int(float(r.split(",")[0])): float(r.split(",")[1]) for r in rows}


def run_variant(run: Path, args, eval_async: bool) -> dict:
    cmd = [sys.executable, str(ROOT / "recipes" / "train.py"), f"task={args.task}", f"method={args.method}",
           "q_min=-50", "seed=0", f"threads={args.threads}", "warmup_steps=0", f"cycles={args.cycles}", "task.epochs=1",
           f"eval_every={args.eval_every}", f"eval_async={str(eval_async).lower()}", "save_replay=false",
           f"run_dir={run}", *args.override]
    env = {**os.environ, "MUJOCO_GL": "egl", "LP_NUM_THREADS": "0"}
    p = subprocess.run(cmd, capture_output=True, text=True, env=env)
    if p.returncode != 0:
        raise SystemExit(p.stdout[-2000:] + p.stderr[-2000:])
    wall, ev = _csv(run, "time/wall_clock"), _csv(run, "time/eval")
    first, last = min(wall), max(wall) - 1
    span = wall[last] - wall[first]
    return {"s_per_cycle": round(span / (last - first), 2),
            "eval_share": round(sum(ev[c] for c in wall if first < c <= last) / span, 3),
            "tests": len(_csv(run, "test/success")), "total_s": round(wall[max(wall)], 1)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--task", default="FetchMovingObstacle")
    ap.add_argument("--method", default="bbox_hgg")
    ap.add_argument("--cycles", type=int, default=6)
    ap.add_argument("--eval-every", type=int, default=2)
    ap.add_argument("--threads", type=int, default=1, help="torch threads of the learner")
    ap.add_argument("--override", nargs="*", default=[], help="more recipe overrides, e.g. episodes=4 (smoke runs)")
    args = ap.parse_args()
    out = {}
    with tempfile.TemporaryDirectory() as tmp:
        for name, flag in (("sync", False), ("async", True)):
            out[name] = run_variant(Path(tmp) / name, args, flag)
            print(name, out[name], flush=True)
    out["speedup"] = round(out["sync"]["s_per_cycle"] / out["async"]["s_per_cycle"], 2)
    emit({"benchmark": "async_eval", "task": args.task, "method": args.method, "cycles": args.cycles,
          "eval_every": args.eval_every, "threads": args.threads, **out, "machine": machine()})


if __name__ == "__main__":
    main()
