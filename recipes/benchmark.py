"""Benchmark tables of finished runs, read from their folders (TorchRL CSV logs, ``config.json``, ``eval-*.json``).

Subcommands (each prints a markdown table, then one JSON line last)::

    python recipes/benchmark.py ab <results folder>     # an A/B of learner configs: <folder>/<arm>/seed<k>/

``ab``: for every arm (a sub-folder) and seed (its ``seed<k>`` run folders), per seed:

* ``reached``: the first cycle whose per-cycle test meets the line at every N (the run's ``reach_line`` if its
  config has one, else the paper's Bbox-HGG line of the task, :func:`bbhgg.train.paper.reach_line`); only cycles
  that logged ``test/success_N<k>`` for every N of the line count (as ``recipes/summarize_runs.py``), so a run whose
  logs lack N = 2 / 4 never reaches it (``line_logged`` false);
* ``best_N0/2/4``: the evaluation of the best checkpoint (``eval-best.json``, ``recipes/evaluate.py``) if present,
  else the best per-cycle test (the highest ``test/success``, the first of equal ones, as the training recipe's
  best rule) at each N; ``best_source`` says which;
* ``final_N0/2/4``: the mean of the last 5 per-cycle tests at each N (fewer if fewer were logged);
* ``longest_parked``: the longest stretch of consecutive tests with ``test/outcome_untouched`` > 0.5 (the puck left
  alone in most episodes), in cycles: ``last - first + eval_every`` (each test stands for its ``eval_every``
  cycles), 0 if none; None where the run did not log the outcome.

Per arm: ``seeds``, ``reached`` (seeds with a reached cycle), ``final_N0_gap`` (the seeds' mean of
``best_N0 - final_N0``: how much of the best checkpoint's N = 0 success the final policy lost) and
``longest_parked_cycles`` (the longest over its seeds). **The chosen arm** is the one with the most seeds reaching
the line; a tie goes to the smaller ``final_N0_gap`` (an arm without one loses the tie), then to the arm name. The
JSON line: ``{"<arm>": {"chosen": bool, "task": ..., "seeds": n, "reached": k, "final_N0_gap": x,
"longest_parked_cycles": c}, ...}``.
"""
from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

from bbhgg.train.paper import meets_line, reach_line
from bbhgg.train.run_logs import read_scalar

TOLERANCES = (0, 2, 4)
FINAL_TESTS = 5
PARKED = 0.5


def _mean(values) -> float | None:
    values = list(values)
    return sum(values) / len(values) if values else None


def _seed_key(run: Path):
    tail = run.name.removeprefix("seed")
    return (0, int(tail), run.name) if tail.isdigit() else (1, 0, run.name)


def parked_stretch(untouched: dict[int, float], eval_every: int = 1, threshold: float = PARKED) -> int | None:
    """The longest run of consecutive logged tests above ``threshold``, in cycles (``last - first + eval_every``);
    0 if none, None if nothing was logged.

    Examples:
        >>> parked_stretch({2: 0.1, 4: 0.8, 6: 0.9, 8: 0.2, 10: 0.7}, eval_every=2)
        4
        >>> parked_stretch({}) is None, parked_stretch({1: 0.0})
        (True, 0)
    """
    if not untouched:
        return None
    best, start = 0, None
    for c in sorted(untouched):
        if untouched[c] > threshold:
            start = c if start is None else start
            best = max(best, c - start + eval_every)
        else:
            start = None
    return best


def seed_figures(run: Path) -> dict:
    """One run folder's A/B figures (see the module docstring)."""
    cfg = json.loads((run / "config.json").read_text())
    task = cfg["task"]["name"]
    line = reach_line(task, cfg.get("reach_line"))
    per_n = {n: read_scalar(run, f"test/success_N{n}") for n in TOLERANCES}
    test = read_scalar(run, "test/success")
    out: dict = {"run": str(run), "task": task, "seed": cfg.get("seed"), "tests": len(test),
                 "last_cycle": max(test) if test else None}
    need = list(line) if line is not None else []
    logged = sorted(set.intersection(*(set(per_n[n]) for n in need))) if need else []
    out["line_logged"] = bool(logged)
    out["reached"] = next((c for c in logged if meets_line({f"success_N{n}": per_n[n][c] for n in need}, line)), None)
    ev = run / "eval-best.json"
    if ev.exists():
        e = json.loads(ev.read_text())
        out["best_source"] = f"eval-best ({e.get('checkpoint', '?')})"
        best = {n: e.get(f"success_N{n}") for n in TOLERANCES}
    elif test:
        c = max(sorted(test), key=lambda k: test[k])
        out["best_source"] = f"test of cycle {c}"
        best = {n: per_n[n].get(c) for n in TOLERANCES}
    else:
        out["best_source"], best = None, {n: None for n in TOLERANCES}
    for n in TOLERANCES:
        out[f"best_N{n}"] = None if best[n] is None else float(best[n])
        last = [per_n[n][c] for c in sorted(per_n[n])[-FINAL_TESTS:]]
        out[f"final_N{n}"] = _mean(last)
    out["final_tests"] = min(FINAL_TESTS, len(per_n[0]))
    out["gap_N0"] = (out["best_N0"] - out["final_N0"]) if None not in (out["best_N0"], out["final_N0"]) else None
    out["longest_parked"] = parked_stretch(read_scalar(run, "test/outcome_untouched"), int(cfg.get("eval_every", 1)))
    return out


def ab(folder: Path) -> dict:
    """The A/B of ``folder``: ``{"arms": {arm: summary}, "seeds": {arm: [seed figures]}}``.

    Raises:
        ValueError: no arm with ``seed<k>`` run folders, or an arm mixing tasks.
    """
    folder = Path(folder)
    seeds: dict[str, list[dict]] = {}
    for arm in sorted(p for p in folder.iterdir() if p.is_dir()):
        runs = sorted((r for r in arm.iterdir() if r.name.startswith("seed") and (r / "config.json").is_file()
                       and (r / "log" / "scalars").is_dir()), key=_seed_key)
        if runs:
            seeds[arm.name] = [seed_figures(r) for r in runs]
    if not seeds:
        raise ValueError(f"no <arm>/seed<k>/ run folders (config.json + log/scalars/) in {folder}")
    arms = {}
    for arm, rows in seeds.items():
        tasks = sorted({r["task"] for r in rows})
        if len(tasks) != 1:
            raise ValueError(f"arm {arm} mixes tasks: {tasks}")
        gaps = [r["gap_N0"] for r in rows if r["gap_N0"] is not None]
        parked = [r["longest_parked"] for r in rows if r["longest_parked"] is not None]
        arms[arm] = {"chosen": False, "task": tasks[0], "seeds": len(rows),
                     "reached": sum(r["reached"] is not None for r in rows),
                     "final_N0_gap": None if not gaps else round(_mean(gaps), 4),
                     "longest_parked_cycles": max(parked) if parked else None}
    chosen = min(arms, key=lambda a: (-arms[a]["reached"],
                                      math.inf if arms[a]["final_N0_gap"] is None else arms[a]["final_N0_gap"], a))
    arms[chosen]["chosen"] = True
    return {"arms": arms, "seeds": seeds}


def _cell(v, digits: int = 2) -> str:
    if v is None:
        return "-"
    return f"{v:.{digits}f}" if isinstance(v, float) else str(v)


def print_ab(out: dict) -> None:
    print("| arm | seed | reached at cycle | best N0 / N2 / N4 | best from | final N0 / N2 / N4 (last tests) | "
          "longest parked (cycles) | tests |")
    print("|---|---|---|---|---|---|---|---|")
    for arm, rows in out["seeds"].items():
        for r in rows:
            reached = r["reached"] if r["reached"] is not None else ("never" if r["line_logged"] else "never (N not logged)")
            best = " / ".join(_cell(r[f"best_N{n}"]) for n in TOLERANCES)
            final = " / ".join(_cell(r[f"final_N{n}"]) for n in TOLERANCES)
            print(f"| {arm} | {r['seed']} | {reached} | {best} | {r['best_source'] or '-'} | {final} ({r['final_tests']}) "
                  f"| {_cell(r['longest_parked'])} | {r['tests']} |")
    print()
    print("| arm | task | seeds | reached | final N0 gap (mean best - final) | longest parked (cycles) | chosen |")
    print("|---|---|---|---|---|---|---|")
    for arm, a in out["arms"].items():
        print(f"| {arm} | {a['task']} | {a['seeds']} | {a['reached']} | {_cell(a['final_N0_gap'], 3)} | "
              f"{_cell(a['longest_parked_cycles'])} | {'yes' if a['chosen'] else ''} |")


def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0],
                                 epilog="python recipes/benchmark.py <subcommand> -h: its arguments")
    sub = ap.add_subparsers(dest="command", required=True)
    p_ab = sub.add_parser("ab", help="an A/B of configs: <folder>/<arm>/seed<k>/ run folders",
                          description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p_ab.add_argument("folder", type=Path, help="the A/B's results folder")
    args = ap.parse_args(argv)
    if args.command == "ab":
        try:
            out = ab(args.folder)
        except (ValueError, FileNotFoundError) as e:
            raise SystemExit(str(e)) from None
        print_ab(out)
        print(json.dumps(out["arms"]))
        return out
    raise SystemExit(f"unknown subcommand {args.command}")   # pragma: no cover - argparse refuses it first


if __name__ == "__main__":
    main(sys.argv[1:])
