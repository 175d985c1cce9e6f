"""The results tables' figures, read from run folders (live ``runs/`` or the committed ``results/``).

For every run folder below the given paths (``config.json`` + ``log/scalars/``), from its TorchRL CSV logs and
``eval-<tag>.json``: cycles run, episodes, the cycle HGG's stop rule fired (``train/hgg_active`` drops to 0), the
first cycle with a penalty (``train/eta`` < -1) and the first at the method's full eta (in a fork: only changes
after its first cycle, the rest is in its source's logs), the best per-cycle test success (the whole-run best
checkpoint), that test's N = 0 success, and its cycle, the process CPU minutes and wall-clock minutes at that cycle,
the first per-cycle test at the line of ``reach_line`` (the run's, else the paper's line of the task: its cycle,
episodes and wall-clock minutes; what ``train.py`` keeps as the ``reached`` checkpoint), and the Fig. 9 figures of
the evaluation (N = 0 / 2 / 4 / no criterion, MuJoCo contact steps and ``collision``-flag steps per episode), and
the loop's breakdown (mean seconds per cycle in collection, updates and tests; with
``eval_async`` the worker's seconds per test; ``--cycles A B``: only over logged cycles A..B, e.g. a stretch where
the run had the machine to itself, and then also the per-cycle tests' means over those cycles: success without the
criterion, at N = 0, and the share of episodes with the puck untouched, each over the cycles that logged it), and the
machines its starts ran on (``starts.jsonl``: CPU model and torch's CPU capability; runs on two CPU types do not
repeat each other bit for bit); with ``--outcomes``, also how the evaluation's episodes end (``outcomes`` of
``recipes/evaluate.py``: clean / touched successes, untouched, wrong goal region, short, overshot and missed
failures, their median final distance); with ``--contacts``, where the touched successes' contact steps happen
(``contacts`` of ``recipes/evaluate.py``: ``bbhgg.train.contacts.contact_geometry``). Prints a markdown table, then
one JSON line with the same figures::

    python recipes/summarize_runs.py results/benchmark/FetchMovingCom runs/benchmark/FetchSlideObstacle [--tag best] [--cycles 50 90]
    python recipes/summarize_runs.py <run folders> --tag latest-000128 best --mean   # + the seeds' mean (std)
    python recipes/summarize_runs.py results/explorations/FetchSlideObstacle --outcomes      # + how the episodes end
    python recipes/summarize_runs.py results/explorations/FetchMovingObstacle --contacts     # + where the touches happen
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from bbhgg.train.evaluate import OUTCOMES as EPISODE_OUTCOMES
from bbhgg.train.paper import meets_line, reach_line
from bbhgg.train.provenance import machine_label, read_starts
from bbhgg.train.run_logs import read_scalar, run_folders

OUTCOMES = (*EPISODE_OUTCOMES, "failed_distance")
TOUCH = ("episodes", "contact_steps", "first_step", "end", "before", "swept", "pushed")   # of contact_geometry


def first(series: dict[int, float], pred, *, forked: bool = False) -> int | None:
    """The first logged cycle where ``pred`` holds; in a fork (``fork_from``), whose logs start after its source's,
    None if it already holds at the first logged cycle (the change happened in the source run)."""
    k = next((k for k in sorted(series) if pred(series[k])), None)
    return None if forked and k is not None and k == min(series) else k


def _window(series: dict[int, float], cycles: tuple[int, int] | None) -> dict[int, float]:
    """The entries of logged cycles A..B (all of them without ``cycles``)."""
    return series if cycles is None else {k: v for k, v in series.items() if cycles[0] <= k <= cycles[1]}


def summarize(run: Path, tag: str | tuple[str, ...] = "best", cycles: tuple[int, int] | None = None) -> dict:
    cfg = json.loads((run / "config.json").read_text())
    test, cpu, wall = read_scalar(run, "test/success"), read_scalar(run, "time/cpu"), read_scalar(run, "time/wall_clock")
    eta, hgg = read_scalar(run, "train/eta"), read_scalar(run, "train/hgg_active")
    per_n = {k: read_scalar(run, f"test/success_N{k}") for k in (0, 2, 4)}
    n0 = per_n[0]
    line = reach_line(cfg["task"]["name"], cfg.get("reach_line"))
    reached = None if line is None else next(              # what train.py keeps as "reached"
        (c for c in sorted(test) if all(c in per_n[k] for k in line)
         and meets_line({f"success_N{k}": per_n[k][c] for k in line}, line)), None)
    env_steps = read_scalar(run, "counters/env_steps")
    forked = bool(cfg.get("fork_from"))
    best = max(sorted(test), key=lambda k: test[k]) if test else None     # the first of equal bests, as the recipe
    out = {
        "run": str(run), "task": cfg["task"]["name"], "method": cfg["method"]["name"], "seed": cfg["seed"],
        "eta": cfg["method"].get("eta"), "cycles": max(env_steps) if env_steps else 0,
        "episodes": (max(env_steps) * cfg["episodes"]) if env_steps else 0,
        "forked_from": cfg.get("fork_from"),
        "hgg_stop": first(hgg, lambda v: v == 0, forked=forked) if cfg["method"].get("hgg") else None,
        "penalty_from": first(eta, lambda v: v < -1, forked=forked),
        "full_eta_from": (first(eta, lambda v: v <= cfg["method"]["eta"], forked=forked)
                          if cfg["method"]["eta"] < -1 else None),
        "best_test": test.get(best), "best_test_N0": n0.get(best), "best_cycle": best,
        "cpu_min_to_best": round(cpu[best] / 60, 1) if best in cpu else None,
        "wall_min_to_best": round(wall[best] / 60, 1) if best in wall else None,
        "reached_cycle": reached, "reached_episodes": reached * cfg["episodes"] if reached is not None else None,
        "wall_min_to_reached": round(wall[reached] / 60, 1) if reached in wall else None,
        "machines": "; ".join(dict.fromkeys(machine_label(r) for r in read_starts(run))) or None,   # in start order
    }
    for stage in ("collect", "update", "eval", "test_wall", "test_cpu"):     # the loop's breakdown: mean seconds
        series = _window(read_scalar(run, f"time/{stage}"), cycles)          # per logged cycle (per test for test_*)
        out[f"{stage}_s"] = round(sum(series.values()) / len(series), 2) if series else None
    if cycles is not None:                                                # the per-cycle tests over A..B
        windows = {name: list(_window(logged, cycles).values()) for name, logged in
                   (("success", test), ("N0", n0), ("untouched", read_scalar(run, "test/outcome_untouched")))}
        for name, series in windows.items():
            out[f"test_{name}_mean"] = round(float(np.mean(series)), 3) if series else None
        out["test_count"] = len(windows["success"])
    tags = (tag,) if isinstance(tag, str) else tag                    # the first of them with an evaluation
    ev = next((run / f"eval-{t}.json" for t in tags if (run / f"eval-{t}.json").exists()), None)
    if ev is not None:
        e = json.loads(ev.read_text())
        out["eval_tag"] = ev.stem.removeprefix("eval-")
        out.update({f"eval_{k}": round(e[k], 3) for k in ("success_N0", "success_N2", "success_N4", "success",
                                                         "contact_steps", "collision_steps") if k in e})
        out["eval_cycle"] = e.get("cycle")
        out.update({f"out_{k}": None if v is None else round(v, 3) for k, v in e.get("outcomes", {}).items()
                    if k in OUTCOMES})
        touched = (e.get("contacts") or {}).get("touched_success", {})     # evaluations before contact_geometry: none
        out.update({f"touch_{k}": None if v is None else round(v, 3) for k, v in touched.items() if k in TOUCH})
    return out


def mean_of_evals(rows: list[dict]) -> dict:
    """Mean and population std of the Fig. 9 figures over the rows that have an evaluation (the tables' seeds row)."""
    evald = [r for r in rows if "eval_success_N0" in r]
    out = {"runs": len(evald)}
    for k in ("eval_success_N0", "eval_success_N2", "eval_success_N4"):
        v = np.array([r[k] for r in evald], dtype=float)
        out[k] = round(float(v.mean()), 3) if len(v) else None
        out[k.replace("eval_", "std_")] = round(float(v.std()), 3) if len(v) else None
    return out


def _cell(v) -> str:
    return "-" if v is None else (f"{v:.2f}" if isinstance(v, float) else str(v))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("paths", nargs="+", type=Path, help="run folders or folders holding them")
    ap.add_argument("--tag", nargs="+", default=["best"],
                    help="which evaluation: eval-<tag>.json, the first of these tags a run has")
    ap.add_argument("--mean", action="store_true",
                    help="add the mean (population std) of N = 0 / 2 / 4 over the evaluated runs")
    ap.add_argument("--outcomes", action="store_true",
                    help="add how the evaluation's episodes end (evaluations made before the outcomes existed: -)")
    ap.add_argument("--contacts", action="store_true",
                    help="add where the touched successes' contact steps happen (contact_geometry: shares of end, "
                         "before, swept, pushed; contact steps and first step; evaluations made before it: -)")
    ap.add_argument("--cycles", nargs=2, type=int, metavar=("A", "B"),
                    help="the loop's breakdown (collect_s, update_s, ..._s) only over logged cycles A..B, and "
                         "the per-cycle tests' means over them (test_success_mean, test_N0_mean, test_untouched_mean)")
    args = ap.parse_args()
    rows = [summarize(r, tuple(args.tag), tuple(args.cycles) if args.cycles else None)
            for r in run_folders(*args.paths)]
    cols = ["run", "cycles", "hgg_stop", "penalty_from", "full_eta_from", "best_test", "best_test_N0", "best_cycle",
            "cpu_min_to_best", "reached_cycle", "wall_min_to_reached",
            "eval_cycle", "eval_success_N0", "eval_success_N2", "eval_success_N4", "eval_success", "eval_contact_steps",
            "eval_collision_steps", "eval_tag", "machines"]
    if args.outcomes:
        cols[-1:-1] = [f"out_{k}" for k in OUTCOMES]
    if args.contacts:
        cols[-1:-1] = [f"touch_{k}" for k in TOUCH]
    if args.cycles:
        cols[-1:-1] = ["test_count", "test_success_mean", "test_N0_mean", "test_untouched_mean"]
    print("| " + " | ".join(cols) + " |\n|" + "---|" * len(cols))
    for r in rows:
        print("| " + " | ".join(_cell(r.get(c)) for c in cols) + " |")
    if args.mean:
        m = mean_of_evals(rows)
        print(f"\nmean (population std) over {m['runs']} evaluated runs: " + " / ".join(
            "-" if m[f"eval_success_N{n}"] is None else f"{m[f'eval_success_N{n}']:.2f} ({m[f'std_success_N{n}']:.2f})"
            for n in (0, 2, 4)))
        print(json.dumps({"runs": rows, "mean": m}))
    else:
        print(json.dumps(rows))


if __name__ == "__main__":
    main()
