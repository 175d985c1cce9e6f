"""Seconds per training cycle at a git revision and at HEAD, interleaved on the same machine, with the stages.

Runs ``recipes/train.py`` with the given overrides (default: the FetchMovingObstacle bbox_hgg config at the
paper's full cycle size, 50 episodes x 100 steps with pixels, 1000 updates, a test every 2 cycles in a worker)
for one warm-up cycle plus ``--cycles`` timed ones (``max_cycles``), once at ``--ref`` (checked out into a
temporary ``git worktree add --detach``, removed afterwards, run with ``PYTHONPATH`` pointing at it) and once at
this checkout's HEAD (its working tree), ``--repeats`` times alternately (ref, head, ref, head, ...), each run in
a fresh temporary run folder. ``warmup_steps=0`` is added (unless the overrides set it) so that every cycle,
the timed ones included, does its updates.

The stages come from ``benchmarks/_cycle_hook.py``'s clocks (as ``loop_profile.py``'s, around the same
functions): physics (the env step less the render inside it), render, encoder, transforms (the transformed env's
step less the env step and the encoder), updates, HGG (the matching), test (the main loop's ``time/eval``:
with ``eval_async`` the time spent handing the test to its worker or waiting for it), checkpoint, and the rest.
Seconds per cycle = the logged ``time/wall_clock`` at the last cycle less that at the warm-up cycle, over
``--cycles``. The run's last cycle also waits for its final test (``AsyncTester.wait_all``), at both revisions
alike; with few cycles that wait weighs on both figures (with 3 timed cycles, a fifth to a quarter of them), while a
run of 152 cycles waits so once. So ``steady_seconds_per_cycle`` gives the cycle of a long run as well: the same
time with the last cycle's wait for its final test replaced by the median test time of the other timed cycles (a
hand-off to the worker, or a wait for a test still running). Last line: one JSON object with both and
``cycle_time_ratio_vs_ref`` (head / ref, median runs; the issue's headline) and ``steady_cycle_time_ratio_vs_ref``.
``--head <override>`` (repeatable) adds an override at HEAD only, for a knob the ref does not have (``--head
learner.precision=auto``: the learner's forward in bfloat16 where the CPU computes it natively).
Without ``--ref``, HEAD alone (``ref_seconds_per_cycle`` and the ratio null): ``benchmarks/gpu_check.sh`` times a
``device=cuda`` cycle so.

    MUJOCO_GL=egl LP_NUM_THREADS=0 python benchmarks/cycle_cost.py --ref 2916dcd [--cycles 3] [--repeats 1] \\
        [--head learner.precision=auto] \\
        [-- task=FetchMovingObstacle method=bbox_hgg q_min=-50 threads=1 eval_every=2 eval_async=true]
"""
from __future__ import annotations

import argparse
import csv
import json
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))
from _common import emit, machine  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
DEFAULT = ["task=FetchMovingObstacle", "method=bbox_hgg", "q_min=-50", "threads=1", "eval_every=2", "eval_async=true"]
STAGES = ("physics", "render", "encoder", "transforms", "updates", "hgg", "test", "checkpoint", "other")


def run_once(tree: Path, overrides: list[str], cycles: int, tmp: Path, tag: str) -> dict:
    run_dir = Path(tempfile.mkdtemp(prefix=f"cycle_{tag}_", dir=tmp))
    out = run_dir.parent / f"{run_dir.name}.json"
    keys = {o.split("=", 1)[0] for o in overrides}
    extra = [f"max_cycles={cycles + 1}", f"run_dir={run_dir}", "resume=false"]
    extra += [] if "warmup_steps" in keys else ["warmup_steps=0"]
    env = {**os.environ, "PYTHONPATH": str(tree), "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl"),
           "LP_NUM_THREADS": os.environ.get("LP_NUM_THREADS", "0")}
    cmd = [sys.executable, str(ROOT / "benchmarks" / "_cycle_hook.py"), str(out), str(tree / "recipes" / "train.py"),
           *overrides, *extra]
    proc = subprocess.run(cmd, cwd=tree, env=env, capture_output=True, text=True)
    if proc.returncode != 0:
        raise RuntimeError(f"{tag} run failed ({proc.returncode}):\n{proc.stdout[-3000:]}\n{proc.stderr[-3000:]}")
    snaps = json.loads(out.read_text())["snapshots"]
    evals = {}
    with open(run_dir / "log" / "scalars" / "time" / "eval.csv") as f:
        for row in csv.reader(f):
            if row:
                evals[int(float(row[0]))] = float(row[1])
    first, last = snaps[0], snaps[-1]
    n = len(snaps) - 1
    d = {k: (last["totals"].get(k, 0.0) - first["totals"].get(k, 0.0)) / n
         for k in set(first["totals"]) | set(last["totals"])}
    per_cycle = (last["wall_clock"] - first["wall_clock"]) / n
    timed = sorted(c for c in evals if c > first["cycle"])
    between = [evals[c] for c in timed[:-1]]   # the other timed cycles' test times (hand-offs, waits)
    final_wait = evals[timed[-1]] - (statistics.median(between) if between else 0.0) if timed else 0.0
    stages = {"physics": d.get("env_step", 0.0) - d.get("render_in_step", 0.0), "render": d.get("render", 0.0),
              "encoder": d.get("encoder", 0.0),
              "transforms": d.get("transformed_step", 0.0) - d.get("env_step", 0.0) - d.get("encoder", 0.0),
              "updates": d.get("updates", 0.0), "hgg": d.get("hgg", 0.0),
              "test": sum(v for c, v in evals.items() if c > first["cycle"]) / n, "checkpoint": d.get("checkpoint", 0.0)}
    stages["other"] = per_cycle - sum(stages.values())
    shutil.rmtree(run_dir, ignore_errors=True)
    out.unlink(missing_ok=True)
    return {"seconds_per_cycle": per_cycle, "steady_seconds_per_cycle": per_cycle - final_wait / n, "stages": stages,
            "timed_cycles": n}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--ref", default=None, help="git revision to compare HEAD with (e.g. 2916dcd); without it HEAD "
                                               "alone (no ratio; e.g. benchmarks/gpu_check.sh)")
    p.add_argument("--cycles", type=int, default=3, help="timed cycles per run, after one warm-up cycle")
    p.add_argument("--repeats", type=int, default=1, help="ref/head pairs, interleaved")
    p.add_argument("--head", action="append", default=[], metavar="OVERRIDE",
                   help="an override at HEAD only (a knob the ref lacks), e.g. learner.precision=auto; repeatable")
    p.add_argument("overrides", nargs="*", help=f"train.py overrides (default: {' '.join(DEFAULT)})")
    args = p.parse_args()
    machine()                        # the imports the final line needs, before minutes of runs
    overrides = args.overrides or DEFAULT
    tmp = Path(tempfile.mkdtemp(prefix="cycle_cost_"))
    ref_tree = tmp / "ref"
    if args.ref is not None:
        subprocess.run(["git", "-C", str(ROOT), "worktree", "add", "--detach", str(ref_tree), args.ref], check=True,
                       capture_output=True)
    runs = {"ref": [], "head": []} if args.ref is not None else {"head": []}
    trees = (("ref", ref_tree), ("head", ROOT)) if args.ref is not None else (("head", ROOT),)
    try:
        for _ in range(args.repeats):
            for tag, tree in trees:
                r = run_once(tree, overrides + (args.head if tag == "head" else []), args.cycles, tmp, tag)
                runs[tag].append(r)
                print(f"{tag:4s} {r['seconds_per_cycle']:7.2f} s per cycle ({r['steady_seconds_per_cycle']:.2f} steady) | "
                      + " ".join(
                    f"{k} {r['stages'][k]:.2f}" for k in STAGES), flush=True)
    finally:
        if args.ref is not None:
            subprocess.run(["git", "-C", str(ROOT), "worktree", "remove", "--force", str(ref_tree)],
                           capture_output=True)
        shutil.rmtree(tmp, ignore_errors=True)
    med = {k: statistics.median(r["seconds_per_cycle"] for r in v) for k, v in runs.items()}
    steady = {k: statistics.median(r["steady_seconds_per_cycle"] for r in v) for k, v in runs.items()}
    stages = {k: {s: statistics.median(r["stages"][s] for r in v) for s in STAGES} for k, v in runs.items()}
    print(f"{'stage':12s} " + " ".join(f"{k + ' s':>8s}" for k in runs))
    for s in STAGES:
        print(f"{s:12s} " + " ".join(f"{stages[k][s]:8.2f}" for k in runs))
    emit({"benchmark": "cycle_cost", "ref": args.ref, "overrides": overrides, "head_overrides": args.head,
          "cycles": args.cycles,
          "repeats": args.repeats, "ref_seconds_per_cycle": med.get("ref"), "head_seconds_per_cycle": med["head"],
          "ref_steady_seconds_per_cycle": steady.get("ref"), "head_steady_seconds_per_cycle": steady["head"],
          "stages": stages, "cycle_time_ratio_vs_ref": med["head"] / med["ref"] if "ref" in med else None,
          "steady_cycle_time_ratio_vs_ref": steady["head"] / steady["ref"] if "ref" in steady else None,
          "machine": machine()})


if __name__ == "__main__":
    main()
