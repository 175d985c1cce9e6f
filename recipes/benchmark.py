"""Benchmark tables of finished runs, read from their folders (TorchRL CSV logs, ``config.json``, ``eval-*.json``).

Subcommands (each prints markdown tables, then one JSON line last)::

    python recipes/benchmark.py ab <results folder>     # an A/B of learner configs: <folder>/<arm>/seed<k>/
    python recipes/benchmark.py ab --arm before=<folder> --arm after=<folder>   # arms from any folders of seed<k>/
    python recipes/benchmark.py summary [results/benchmark] [--eval-seed 20261224] [--episodes 300]
    python recipes/benchmark.py diagnosis <results folder of an A/B>   # the live diagnosis series of its runs
    python recipes/benchmark.py choice results/ab/<Task> [results/ab2/<Task> [results/ab3/<Task>]]   # the A/Bs' choice
    python recipes/benchmark.py ship [results/benchmark] [--method bbox_hgg]   # the seed each task ships
    python recipes/benchmark.py same_learning --before <folder> [...] --after <folder> [...] [--seeds 3]
    python recipes/benchmark.py repeat <run folder> <run folder>   # does one run repeat the other's logs?

``ab``: for every arm (a sub-folder, or a ``--arm NAME=FOLDER``) and seed (its ``seed<k>`` run folders), per seed:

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

A run that tested an average of the actor beside it (``average_cycles`` > 0; ``recipes/conf/average``) also gives
the arm ``<arm>_average``: the same seeds' figures from ``test_average/`` and ``eval-best_average.json`` (a paired
arm: the same runs, the same test episodes, training unchanged).

Per arm: ``seeds``, ``complete_seeds`` (seeds whose last test is at their budget and that have
``eval-best.json``; ``--complete N`` exits 1 unless every arm has N), ``reached`` (seeds with a reached cycle) and
``reached_cycles`` (those cycles, sorted), ``final_N0_gap`` (the seeds' mean of
``best_N0 - final_N0``: how much of the best checkpoint's N = 0 success the final policy lost) and
``longest_parked_cycles`` (the longest over its seeds), and ``lost_attempts`` (the attempts set aside in
``<arm>/lost/`` when a run's folder went unfinished with its machine and the run started again: launched runs,
counted, not in the figures). **The chosen arm** is the one with the most seeds reaching
the line; a tie goes to the smaller ``final_N0_gap`` (an arm without one loses the tie), then to the arm name;
``--chosen ARM`` marks an arm chosen elsewhere instead (FetchSlideObstacle's step runs the FetchMovingObstacle
A/Bs' choice, with its paired average beside it, and chooses nothing itself). The JSON line: ``{"<arm>":
{"chosen": bool, "task": ..., "seeds": n, "reached": k, "final_N0_gap": x, "longest_parked_cycles": c}, ...}``.

``summary``: the protocol's tables (docs/results.md, "Protocol"), from ``<folder>/<task>/<method>/seed<k>/`` run
folders (``results/benchmark`` by default: ``recipes/archive_runs.py`` copies the benchmark configs' runs there;
a folder ``<method>`` may be an ablation's, e.g. ``bbox_hgg_no_state``). Per seed: the budget (the config's
``max_cycles``, or ``task.epochs x cycles``), the last cycle logged, and the held-out evaluations of the best and
the final checkpoint (``eval-best.json``, ``eval-latest.json``: ``recipes/evaluate.py tag=best|latest``). A seed
counts when it ran its whole budget and both evaluations are on ``--episodes`` episodes (at least) of
``--eval-seed``; the others are listed as not counted, with the reason. Per task and method over the counted
seeds: best and final success at N = 0, 2, 4 (mean, sample std, 95 % t-interval), beside the paper's Bbox-HGG
line. The JSON line: ``{"<task>": {"<method>": {"seeds": [...], "budget_cycles": n, "eval_seed": s,
"eval_episodes": k, "best": {"N0": x, "N2": x, "N4": x}, "final": {...}, "ci95_N0": [lo, hi], "sd": {...},
"not_counted": {seed: reason}, "lost_attempts": n}}}`` (``lost_attempts`` as for ``ab``; ``"meets_paper"`` too where the paper has a line for the task:
the best-checkpoint means at or above it at every N).

``diagnosis``: the series ``recipes/sweeps/diagnose_live.sh`` keeps (``<arm>/seed<k>/diagnosis/cycle<n>.json``,
one ``recipes/diagnose.py`` JSON line per sample), one row per sample beside the per-cycle test nearest before it:
the test's success and untouched share; the critic on the sample's episodes (``Q(pi) - Q(still)``, the share of
steps where holding still is valued above the policy's action, on all episodes and on the parked ones); what the
updates are fed (relabelled goals equal to the start, rows from untouched episodes and from the newest cycle,
each against its share of the buffer); and how far the actor and the critic moved since the sample's previous
checkpoint; and the critic's bias on the sample's first states, ``Q(s_0, pi(s_0))`` minus the true discounted
return, on the parked episodes and on the crossing successes (> 0: the critic expects more than the episodes
got). Then, per arm, the samples grouped by what the policy does (:func:`diagnosis_state`: ``parked``, more than
half of the sample's episodes with the puck untouched; else ``failing`` or ``succeeding``, the nearest test below
or at least 0.5) with each figure's mean over the group, and the draw ratios (rows drawn from untouched and from
the newest episodes divided by their share of the buffer: 1 is a uniform draw). And per seed, from every run's
logs, the churn of its per-cycle tests (:func:`churn`): after its first test at ``CHURN_LEVEL`` (0.8) or above, how
many tests fell ``CHURN_DROP`` (0.3) or more below the best test before them, and the mean absolute change between
consecutive tests over its last ``CHURN_TESTS`` (20) tests. The JSON line: ``{"runs": {"<arm>": {"<seed>": [row,
...]}}, "groups": {"<arm>": {"<state>": {"samples": n, ...}}}, "groups_from_cycle": c, "churn": {"<arm>":
{"<seed>": {...}}}}`` (``--from-cycle C``: the groups leave out the samples before cycle C).

``choice``: the config the learner A/Bs chose (docs/learner-ab.md), for the sweeps that use it. The first A/B
(``--complete`` 6 seeds per arm, or it fails) chooses an arm, a ``learner``. If that arm meets both targets
(:func:`met_targets`: at least ``TARGET_REACHED`` seeds at the line, a mean best - final gap at N = 0 of at most
``TARGET_GAP``), it is the choice. If not, the second A/B decides (its folder given, complete, or there is no
choice yet): its arms are ``<learner>`` and ``<learner>_starved_uniform``, and the second adds
``replay=starved_uniform``. If the second's arm misses a target too, the third A/B (its folder given and complete)
decides which actor of that config is tested, checkpointed and shipped: its runs, ``<arm>/seed<k>``, test the
live actor and an average of it (``average=five_cycles``), so it has the paired arms ``<arm>`` and
``<arm>_average``; the latter adds ``average=five_cycles`` and makes ``tested`` ``"average"``. The JSON line:
``{"first": {"folder": ..., "arm": a, "met_targets": bool}, "second": {...} or null, "third": {...} or null,
"arm": the config's arm (the first's or the second's) or null, "overrides": ["learner=<a>", ...] or null,
"tested": "live" | "average" | null}`` (``overrides`` null: the first missed a target and the second has not run;
``tested`` null: the actor is not chosen yet, the third A/B being needed and not finished).

``ship``: the protocol's shipping rule (docs/results.md, "Protocol"), from the same run folders as ``summary``: per
task, among the ``--method`` runs that ran their whole budget, the seed whose best checkpoint has the highest
per-cycle test success (the run's highest ``test/success``, the first of equal ones: the checkpoint its ``best`` tag
holds; ``test_average/success`` and ``best_average`` for a run that kept an average of the actor), a tie going to
the lower seed. It reads only the training-time tests, never a held-out evaluation. It prints every candidate and
the export command of the chosen one (``recipes/export_policy.py``, with the run folder of the run's
``config.json``). The JSON line: ``{"<task>": {"seed": k or null, "run_dir": ..., "tag": "best" | "best_average",
"cycle": c, "test": x, "export": "python recipes/export_policy.py ...", "candidates": {"<seed>": {"cycle": c,
"test": x, "complete": bool}}, "all_complete": bool}}`` (``seed`` null, with a ``reason``, where no run is
complete; ``all_complete`` false: some run has not finished, so the pick is provisional and may change).

``same_learning``: does a change that should not change learning (the learner's precision, say) learn as before?
``--before`` folders of ``seed<k>`` runs of the config before it, ``--after`` folders of the changed config's runs
(each repeatable: the folders of one side are pooled). It passes when the after runs have ``--seeds`` complete seeds
(their budget run and ``eval-best.json`` written), every one of them reaches the line (``ab``'s ``reached``), and
their mean first-reach cycle is at most the before seeds' mean plus two standard errors of a mean of that many seeds
(``mean + 2 sd / sqrt(n)``, over the before seeds that reached it). The JSON line: ``{"before": {"seeds", "reached",
"reached_cycles", "mean", "sd", "update_seconds"}, "after": {"seeds", "complete_seeds", "reached", "reached_cycles",
"mean", "best_N0", "final_N0", "update_seconds"}, "threshold": t, "passed": bool or null}`` (``passed`` null, with a
``reason``, while the after runs are not complete); ``update_seconds``: per seed, the median of its cycles' logged
``time/update`` (a timing, which depends on what else the host ran; the idle benchmarks give the fair speed figure).

``repeat``: does one run repeat another (a run started again after its attempt was lost, the same seed on another
machine)? Every CSV series below ``log/scalars/`` but the timings (``time/``), compared row by row, text for text,
over the rows both have. The JSON line: ``{"series": n, "identical": k, "only_in": {"a": [...], "b": [...]},
"rows_compared": r, "last_cycle_compared": c, "differences": {"<series>": {"row": i, "a": "...", "b": "..."}}}``
(the first differing row of each series that differs).
"""
from __future__ import annotations

import argparse
import json
import math
import shlex
import statistics
import sys
from pathlib import Path, PurePosixPath

from bbhgg.train.config import ExperimentConfig, budget_cycles
from bbhgg.train.paper import PAPER_BBOX_HGG, meets_line, reach_line
from bbhgg.train.run_logs import read_scalar

TOLERANCES = (0, 2, 4)
FINAL_TESTS = 5
PARKED = 0.5


def _mean(values) -> float | None:
    values = list(values)
    return sum(values) / len(values) if values else None


def _seed_order(seed: str):
    """A seed folder's name less ``seed``, in numeric order: ``"9"`` before ``"10"``, a lost attempt ``"102.1"``
    after ``"102"``."""
    head, _, tail = seed.partition(".")
    return (int(head), int(tail) if tail.isdigit() else 0) if head.isdigit() else (math.inf, 0)


def _seed_key(run: Path):
    """A ``seed<k>`` run folder's place: by seed (:func:`_seed_order`), then by name."""
    return (*_seed_order(run.name.removeprefix("seed")), run.name)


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


#: Per tested policy of a run: its per-cycle tests' log prefix and its best checkpoint's tag.
POLICY_LOGS = {"live": ("test", "best"), "average": ("test_average", "best_average")}


def averages(run: Path) -> bool:
    """Did the run test an average of the actor beside it (``average_cycles`` > 0 in its ``config.json``)?"""
    return float(json.loads((run / "config.json").read_text()).get("average_cycles", 0) or 0) > 0


def seed_figures(run: Path, policy: str = "live") -> dict:
    """One run folder's A/B figures (see the module docstring), of its live actor or (``policy="average"``) of
    its average of the actor (logs ``test_average/``, evaluation ``eval-best_average.json``)."""
    prefix, best_tag = POLICY_LOGS[policy]
    cfg = json.loads((run / "config.json").read_text())
    task = cfg["task"]["name"]
    line = reach_line(task, cfg.get("reach_line"))
    per_n = {n: read_scalar(run, f"{prefix}/success_N{n}") for n in TOLERANCES}
    test = read_scalar(run, f"{prefix}/success")
    ev = run / f"eval-{best_tag}.json"
    out: dict = {"run": str(run), "task": task, "seed": cfg.get("seed"), "policy": policy, "tests": len(test),
                 "last_cycle": max(test) if test else None, "budget_cycles": _budget(cfg)}
    out["complete"] = (out["last_cycle"] is not None and out["budget_cycles"] is not None
                       and out["last_cycle"] >= out["budget_cycles"] and ev.is_file())
    need = list(line) if line is not None else []
    logged = sorted(set.intersection(*(set(per_n[n]) for n in need))) if need else []
    out["line_logged"] = bool(logged)
    out["reached"] = next((c for c in logged if meets_line({f"success_N{n}": per_n[n][c] for n in need}, line)), None)
    if ev.exists():
        e = json.loads(ev.read_text())
        out["best_source"] = f"eval-{best_tag} ({e.get('checkpoint', '?')})"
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
    out["longest_parked"] = parked_stretch(read_scalar(run, f"{prefix}/outcome_untouched"), int(cfg.get("eval_every", 1)))
    return out


def ab(folder: Path | None = None, *, arms: dict[str, Path] | None = None, chosen: str | None = None) -> dict:
    """The A/B of ``folder`` (its sub-folders are the arms) or of ``arms`` (arm name -> a folder of ``seed<k>`` run
    folders, e.g. an archived config's folder beside an A/B arm's): ``{"arms": {arm: summary}, "seeds": {arm: [seed
    figures]}}``. ``chosen``: the arm chosen elsewhere, marked instead of the rule's (a later step that runs an
    A/B's choice on another task, with its paired average beside it, chooses nothing itself).

    Raises:
        ValueError: no arm with ``seed<k>`` run folders, an arm mixing tasks, both or neither of ``folder`` and
            ``arms``, or a ``chosen`` that is no arm.
    """
    if (folder is None) == (arms is None):
        raise ValueError("give either the A/B's folder or its arms (name -> folder), not both or neither")
    dirs = ({p.name: p for p in sorted(p for p in Path(folder).iterdir() if p.is_dir())} if arms is None
            else {name: Path(p) for name, p in arms.items()})
    seeds: dict[str, list[dict]] = {}
    folders = dict(dirs)                    # arm -> its folder (a paired arm: its runs' folder)
    for name, arm in dirs.items():
        if not arm.is_dir():
            raise ValueError(f"arm {name}: no folder {arm}")
        runs = run_folders(arm)
        if runs:
            seeds[name] = [seed_figures(r) for r in runs]
            if paired := [r for r in runs if averages(r)]:    # the same runs' average of the actor: a paired arm
                seeds[f"{name}_average"] = [seed_figures(r, "average") for r in paired]
                folders[f"{name}_average"] = arm
    if not seeds:
        raise ValueError(f"no <arm>/seed<k>/ run folders (config.json + log/scalars/) in {folder if arms is None else ', '.join(map(str, dirs.values()))}")
    arms = {}
    for arm, rows in seeds.items():
        tasks = sorted({r["task"] for r in rows})
        if len(tasks) != 1:
            raise ValueError(f"arm {arm} mixes tasks: {tasks}")
        gaps = [r["gap_N0"] for r in rows if r["gap_N0"] is not None]
        parked = [r["longest_parked"] for r in rows if r["longest_parked"] is not None]
        arms[arm] = {"chosen": False, "task": tasks[0], "seeds": len(rows),
                     "complete_seeds": sum(r["complete"] for r in rows),
                     "lost_attempts": _lost_attempts(folders[arm]),
                     "reached": sum(r["reached"] is not None for r in rows),
                     "reached_cycles": sorted(r["reached"] for r in rows if r["reached"] is not None),
                     "final_N0_gap": None if not gaps else round(_mean(gaps), 4),
                     "longest_parked_cycles": max(parked) if parked else None}
    if chosen is not None and chosen not in arms:
        raise ValueError(f"--chosen {chosen}: no such arm (the arms: {', '.join(arms)})")
    chosen = chosen or min(arms, key=lambda a: (-arms[a]["reached"],
                                                math.inf if arms[a]["final_N0_gap"] is None else arms[a]["final_N0_gap"], a))
    arms[chosen]["chosen"] = True
    return {"arms": arms, "seeds": seeds}


TARGET_REACHED, TARGET_GAP, AB_SEEDS = 5, 0.05, 6


def met_targets(arm: dict) -> bool:
    """Does an A/B arm's summary (:func:`ab`) meet the A/B's targets (at least ``TARGET_REACHED`` seeds at the
    line, a mean best - final gap at N = 0 of at most ``TARGET_GAP``)?

    Examples:
        >>> met_targets({"reached": 5, "final_N0_gap": 0.04}), met_targets({"reached": 5, "final_N0_gap": 0.1})
        (True, False)
    """
    return arm["reached"] >= TARGET_REACHED and arm["final_N0_gap"] is not None and arm["final_N0_gap"] <= TARGET_GAP


def incomplete(arms: dict, seeds: int) -> str | None:
    """Why an A/B's arms (:func:`ab`'s ``"arms"``) do not all have ``seeds`` complete seeds, or None if they do."""
    short = {a: s["complete_seeds"] for a, s in arms.items() if s["complete_seeds"] < seeds}
    return f"seeds finished and evaluated per arm {short}, {seeds} needed" if short else None


def _complete_choice(folder: Path, seeds: int) -> tuple[str, dict]:
    arms = ab(folder)["arms"]
    if why := incomplete(arms, seeds):
        raise ValueError(f"the A/B of {folder} is not complete: {why}")
    arm = next(a for a, s in arms.items() if s["chosen"])
    return arm, arms[arm]


#: The third A/B's average of the actor (recipes/conf/average/<name>.yaml).
AVERAGE = "five_cycles"


def choice(first: Path, second: Path | None = None, third: Path | None = None, seeds: int = AB_SEEDS) -> dict:
    """The config the A/Bs chose (see the module docstring).

    Raises:
        ValueError: an A/B that is needed and not complete, or a second (third) A/B whose arms are not the ones
            the first (second) A/B's choice calls for.
    """
    arm, summary = _complete_choice(first, seeds)
    out = {"first": {"folder": str(first), "arm": arm, "met_targets": met_targets(summary)}, "second": None,
           "third": None, "arm": None, "overrides": None, "tested": None}
    if out["first"]["met_targets"]:
        return {**out, "arm": arm, "overrides": [f"learner={arm}"], "tested": "live"}
    if second is None or not Path(second).is_dir():
        return out
    starved = f"{arm}_starved_uniform"
    arms = {p.name for p in Path(second).iterdir() if p.is_dir()}
    if arms != {arm, starved}:
        raise ValueError(f"the second A/B's arms should be {arm} and {starved}; {second} has {sorted(arms)}")
    arm2, summary2 = _complete_choice(second, seeds)
    out = {**out, "second": {"folder": str(second), "arm": arm2, "met_targets": met_targets(summary2)},
           "arm": arm2, "overrides": [f"learner={arm}"] + (["replay=starved_uniform"] if arm2 == starved else [])}
    if out["second"]["met_targets"]:
        return {**out, "tested": "live"}
    if third is None or not Path(third).is_dir():
        return out                          # the config is chosen; which of its actors to test is not yet
    arms = {p.name for p in Path(third).iterdir() if p.is_dir()}
    if arms != {arm2}:
        raise ValueError(f"the third A/B's runs should be in {third}/{arm2}; it has {sorted(arms)}")
    arm3, summary3 = _complete_choice(third, seeds)
    tested = "average" if arm3 == f"{arm2}_average" else "live"
    return {**out, "third": {"folder": str(third), "arm": arm3, "met_targets": met_targets(summary3)},
            "overrides": out["overrides"] + ([f"average={AVERAGE}"] if tested == "average" else []), "tested": tested}


def print_choice(out: dict) -> None:
    for which in ("first", "second", "third"):
        if (a := out[which]) is not None:
            print(f"{which} A/B ({a['folder']}): {a['arm']}, targets {'met' if a['met_targets'] else 'missed'}")
    if not out["overrides"]:
        print("chosen: none yet (the first A/B's arm missed a target and the second A/B has not finished)")
        return
    print("chosen: " + " ".join(out["overrides"]) + (
        f", testing and shipping the {out['tested']} actor" if out["tested"] else
        ", the actor to test and ship not yet (the second A/B's arm missed a target and the third has not finished)"))


def _named_folders(pairs: list[str] | None) -> dict[str, Path] | None:
    """``["before=path", ...]`` -> ``{"before": Path("path"), ...}`` (None for None)."""
    if pairs is None:
        return None
    out = {}
    for pair in pairs:
        name, sep, path = pair.partition("=")
        if not sep or not name or not path or name in out:
            raise ValueError(f"--arm wants NAME=FOLDER with distinct names, got {pair!r}")
        out[name] = Path(path)
    return out


def _lost_attempts(arm: Path) -> int:
    """Attempts of an arm's runs whose folders were lost unfinished with their machine and that started again
    (``<arm>/lost/seed<k>.<n>``, set aside by ``recipes/sweeps/_lib.sh``): launched runs, so they are counted."""
    lost = arm / "lost"
    return sum(1 for r in lost.iterdir() if r.name.startswith("seed")) if lost.is_dir() else 0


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
    print("| arm | task | seeds | reached | final N0 gap (mean best - final) | longest parked (cycles) | "
          "attempts lost and started again | chosen |")
    print("|---|---|---|---|---|---|---|---|")
    for arm, a in out["arms"].items():
        at = f" (at {', '.join(map(str, a['reached_cycles']))})" if a["reached_cycles"] else ""
        print(f"| {arm} | {a['task']} | {a['seeds']} | {a['reached']}{at} | {_cell(a['final_N0_gap'], 3)} | "
              f"{_cell(a['longest_parked_cycles'])} | {a['lost_attempts']} | {'yes' if a['chosen'] else ''} |")


# --- summary: the protocol's tables --------------------------------------------------------------------------
PROTOCOL_EVAL_SEED = 20261224
PROTOCOL_EPISODES = 300


def t_interval(values: list[float], level: float = 0.95) -> tuple[float | None, float | None, list | None]:
    """Mean, sample std and the two-sided ``level`` t-interval of the mean (None where undefined).

    Examples:
        >>> m, sd, ci = t_interval([0.8, 0.9, 1.0])
        >>> round(m, 2), round(sd, 2), [round(x, 3) for x in ci]
        (0.9, 0.1, [0.652, 1.148])
        >>> t_interval([0.5])
        (0.5, None, None)
        >>> t_interval([])
        (None, None, None)
    """
    from scipy.stats import t as student_t

    n = len(values)
    if n == 0:
        return None, None, None
    mean = sum(values) / n
    if n == 1:
        return mean, None, None
    sd = math.sqrt(sum((v - mean) ** 2 for v in values) / (n - 1))
    half = float(student_t.ppf(0.5 + level / 2, n - 1)) * sd / math.sqrt(n)
    return mean, sd, [mean - half, mean + half]


def run_folders(folder: Path) -> list[Path]:
    """The ``seed<k>`` run folders (``config.json`` and ``log/scalars/``) directly below ``folder``, by seed."""
    return sorted((r for r in folder.iterdir() if r.name.startswith("seed") and (r / "config.json").is_file()
                   and (r / "log" / "scalars").is_dir()), key=_seed_key)


def _budget(cfg: dict) -> int | None:
    """A saved config's budget in cycles (None where it says neither ``task.epochs`` nor ``max_cycles``)."""
    return budget_cycles(cfg.get("task", {}).get("epochs"), cfg.get("cycles", ExperimentConfig.cycles),
                         cfg.get("max_cycles"))


def summary_seed(run: Path, eval_seed: int, episodes: int) -> dict:
    """One run folder's protocol figures: budget, last cycle, the held-out best and final evaluations, and
    ``counted`` / ``reason`` (a seed counts when it ran its whole budget and both evaluations are on at least
    ``episodes`` episodes of ``eval_seed``). A run that kept an average of the actor (``average_cycles`` > 0: the
    third A/B chose it) is reported by the average's: ``eval-best_average.json`` and ``eval-latest-average.json``."""
    cfg = json.loads((run / "config.json").read_text())
    test = read_scalar(run, "test/success")
    out = {"seed": cfg.get("seed"), "task": cfg["task"]["name"], "budget_cycles": _budget(cfg),
           "last_cycle": max(test) if test else None, "learner": cfg.get("learner", {}).get("name", "ddpg")}
    reasons = []
    if out["budget_cycles"] is None or out["last_cycle"] is None or out["last_cycle"] < out["budget_cycles"]:
        reasons.append(f"ran {out['last_cycle'] or 0} of {out['budget_cycles']} cycles")
    out["actor"] = "average" if averages(run) else "live"     # a run that kept an average reports the average's
    for key, tag in zip(("best", "final"), ("best_average", "latest-average") if out["actor"] == "average"
                        else ("best", "latest")):
        f = run / f"eval-{tag}.json"
        if not f.is_file():
            out[key] = None
            reasons.append(f"no eval-{tag}.json")
            continue
        e = json.loads(f.read_text())
        out[key] = {f"N{n}": e.get(f"success_N{n}") for n in TOLERANCES}
        out[f"{key}_checkpoint"] = e.get("checkpoint")
        if e.get("eval_seed") != eval_seed or (e.get("episodes") or 0) < episodes:
            reasons.append(f"eval-{tag}.json on {e.get('episodes')} episodes of seed {e.get('eval_seed')}")
        if any(v is None for v in out[key].values()):
            reasons.append(f"eval-{tag}.json lacks N = {list(TOLERANCES)}")
    out["counted"], out["reason"] = not reasons, "; ".join(reasons)
    return out


def _one_or_all(rows: list[dict], key: str):
    """The value the rows share at ``key``, or the sorted list of their values where they differ."""
    values = sorted({r[key] for r in rows}, key=str)
    return values[0] if len(values) == 1 else values


def summary(folder: Path, eval_seed: int = PROTOCOL_EVAL_SEED, episodes: int = PROTOCOL_EPISODES) -> dict:
    """The protocol's figures of ``folder`` (``<task>/<method>/seed<k>/``): ``{"tasks": {task: {method: figures}},
    "seeds": {task: {method: [seed rows]}}}`` (see the module docstring).

    Raises:
        ValueError: no ``<task>/<method>/seed<k>/`` run folders, or a task folder holding another task's runs.
    """
    folder = Path(folder)
    tasks: dict = {}
    rows_of: dict = {}
    for task_dir in sorted(p for p in folder.iterdir() if p.is_dir()) if folder.is_dir() else []:
        for method_dir in sorted(p for p in task_dir.iterdir() if p.is_dir()):
            runs = run_folders(method_dir)
            if not runs:
                continue
            rows = [summary_seed(r, eval_seed, episodes) for r in runs]
            if {r["task"] for r in rows} != {task_dir.name}:
                raise ValueError(f"{method_dir} holds runs of {sorted({r['task'] for r in rows})}, "
                                 f"not {task_dir.name}")
            counted = [r for r in rows if r["counted"]]
            fig: dict = {"seeds": [r["seed"] for r in counted], "budget_cycles": _one_or_all(rows, "budget_cycles"),
                         "eval_seed": eval_seed, "eval_episodes": episodes, "learner": _one_or_all(rows, "learner")}
            for key in ("best", "final"):
                fig[key], fig.setdefault("sd", {})[key] = {}, {}
                for n in TOLERANCES:
                    m, sd, ci = t_interval([r[key][f"N{n}"] for r in counted])
                    fig[key][f"N{n}"] = None if m is None else round(m, 4)
                    fig["sd"][key][f"N{n}"] = None if sd is None else round(sd, 4)
                    if n == 0:
                        fig[f"ci95_N0{'' if key == 'best' else '_final'}"] = (
                            None if ci is None else [round(x, 4) for x in ci])
            line = PAPER_BBOX_HGG.get(task_dir.name)
            if line is not None and counted:
                fig["meets_paper"] = meets_line({f"success_N{n}": fig["best"][f"N{n}"] for n in line}, line)
            fig["not_counted"] = {str(r["seed"]): r["reason"] for r in rows if not r["counted"]}
            fig["lost_attempts"] = _lost_attempts(method_dir)   # started again after their folders were lost
            tasks.setdefault(task_dir.name, {})[method_dir.name] = fig
            rows_of.setdefault(task_dir.name, {})[method_dir.name] = rows
    if not tasks:
        raise ValueError(f"no <task>/<method>/seed<k>/ run folders (config.json + log/scalars/) in {folder}")
    return {"tasks": tasks, "seeds": rows_of}


def _safe_run_dir(value) -> str | None:
    """A run folder named by an (untrusted) ``config.json``: a relative path without ``..``, else None."""
    if not isinstance(value, str) or not value:
        return None
    path = PurePosixPath(value)
    return None if path.is_absolute() or ".." in path.parts or "\\" in value else str(path)


def ship_candidate(run: Path) -> dict:
    """One run folder's candidacy for its task's shipped agent: the tested actor's tag (``best``, or
    ``best_average`` where the run kept an average of the actor), the first cycle of its highest per-cycle test
    success and that success, and ``complete`` (it ran its whole budget)."""
    cfg = json.loads((run / "config.json").read_text())
    prefix, tag = POLICY_LOGS["average" if averages(run) else "live"]
    test = read_scalar(run, f"{prefix}/success")
    budget = _budget(cfg)
    cycle = max(sorted(test), key=lambda c: test[c]) if test else None     # max keeps the first of equal ones
    return {"seed": cfg.get("seed"), "task": cfg["task"]["name"], "tag": tag, "cycle": cycle,
            "test": None if cycle is None else round(float(test[cycle]), 4), "run_dir": _safe_run_dir(cfg.get("run_dir")),
            "complete": bool(test) and budget is not None and max(test) >= budget}


def ship(folder: Path, method: str = "bbox_hgg") -> dict:
    """The shipping rule on ``folder`` (``<task>/<method>/seed<k>/``): ``{task: choice}`` (see the module docstring).

    Raises:
        ValueError: no ``<task>/<method>/seed<k>/`` run folders, or a task folder holding another task's runs.
    """
    folder, out = Path(folder), {}
    for method_dir in sorted(folder.glob(f"*/{method}")) if folder.is_dir() else []:
        rows = [ship_candidate(r) for r in run_folders(method_dir)]
        if not rows:
            continue
        task = method_dir.parent.name
        if {r["task"] for r in rows} != {task}:
            raise ValueError(f"{method_dir} holds runs of {sorted({r['task'] for r in rows})}, not {task}")
        done = [r for r in rows if r["complete"] and r["test"] is not None]
        fig: dict = {"candidates": {str(r["seed"]): {k: r[k] for k in ("cycle", "test", "complete")} for r in rows},
                     "all_complete": len(done) == len(rows)}
        if not done:
            out[task] = {"seed": None, "reason": f"no {method} run of {task} ran its whole budget", **fig}
            continue
        best = min(done, key=lambda r: (-r["test"], r["seed"]))                  # a tie goes to the lower seed
        run_dir = best["run_dir"] or f"<the run folder of {method_dir.name}/seed{best['seed']}>"
        export = (f"python recipes/export_policy.py run_dir={shlex.quote(run_dir)} tag={best['tag']} "
                  f"out=bbhgg/agents/{task}")
        out[task] = {k: best[k] for k in ("seed", "run_dir", "tag", "cycle", "test")} | {"export": export, **fig}
    if not out:
        raise ValueError(f"no <task>/{method}/seed<k>/ run folders (config.json + log/scalars/) in {folder}")
    return out


def _learning(rows: list[dict]) -> dict:
    cycles = sorted(r["reached"] for r in rows if r["reached"] is not None)
    mean = _mean(cycles)
    sd = math.sqrt(sum((c - mean) ** 2 for c in cycles) / (len(cycles) - 1)) if len(cycles) > 1 else None
    return {"seeds": len(rows), "complete_seeds": sum(r["complete"] for r in rows), "reached": len(cycles),
            "reached_cycles": cycles, "mean": None if mean is None else round(mean, 2),
            "sd": None if sd is None else round(sd, 2)}


def same_learning(before: list[Path], after: list[Path], seeds: int = 3) -> dict:
    """The ``same_learning`` check (see the module docstring): ``{"before", "after", "threshold", "passed"}``.

    Raises:
        ValueError: a folder without ``seed<k>`` runs, runs of more than one task, or fewer than two before seeds
            that reached the line (no spread to compare with).
    """
    groups = {name: [r for f in folders for r in run_folders(Path(f))] for name, folders in
              (("before", before), ("after", after))}
    for name, runs in groups.items():
        if not runs:
            raise ValueError(f"no seed<k>/ run folders (config.json + log/scalars/) in the {name} folder(s)")
    rows = {name: [seed_figures(r) for r in runs] for name, runs in groups.items()}
    tasks = sorted({r["task"] for v in rows.values() for r in v})
    if len(tasks) != 1:
        raise ValueError(f"the runs are of more than one task: {tasks}")
    b, a = _learning(rows["before"]), _learning(rows["after"])
    a["seeds_list"] = [r["seed"] for r in rows["after"]]
    for name, g in (("before", b), ("after", a)):   # timing only: it depends on what shared the host
        g["update_seconds"] = {str(r["seed"]): round(statistics.median(v), 1) if v else None
                               for r in rows[name] for v in [list(read_scalar(r["run"], "time/update").values())]}
    for k in ("best_N0", "final_N0"):               # the after seeds' means, for the record beside the rule
        a[k] = _mean([r[k] for r in rows["after"] if r[k] is not None])
    if b["sd"] is None:
        raise ValueError("fewer than two before seeds reached the line: no spread to compare with")
    threshold = round(b["mean"] + 2 * b["sd"] / math.sqrt(seeds), 2)
    out = {"task": tasks[0], "before": b, "after": a, "threshold": threshold, "seeds_needed": seeds}
    if a["complete_seeds"] < seeds:
        return {**out, "passed": None, "reason": f"{a['complete_seeds']} of the {seeds} after seeds are complete"}
    done = [r for r in rows["after"] if r["complete"]]
    reached = [r["reached"] for r in done]
    passed = None not in reached and _mean(reached) <= threshold
    return {**out, "passed": passed, "reason": "every seed reached the line, within the threshold" if passed else
            "a seed never reached the line" if None in reached else
            f"their mean first-reach cycle {_mean(reached):.1f} is above {threshold}"}


def print_same_learning(out: dict) -> None:
    print(f"### {out['task']}: the same learning?\n\n| runs | seeds | reached | at cycles | mean | sd |\n|---|---|---|---|---|---|")
    for name in ("before", "after"):
        g = out[name]
        print(f"| {name} | {g['seeds']} | {g['reached']} | {', '.join(map(str, g['reached_cycles']))} | "
              f"{_cell(g['mean'], 1)} | {_cell(g['sd'], 1)} |")
    print(f"\nthreshold (before mean + 2 sd / sqrt({out['seeds_needed']})): {out['threshold']}; "
          f"passed: {out['passed']} ({out['reason']})\n")
    for name in ("before", "after"):
        secs = ", ".join(f"{k}: {_cell(v, 1)}" for k, v in out[name]["update_seconds"].items())
        print(f"{name}: median seconds of a cycle's updates per seed (timing: the host's load counts) {secs}")
    print()


def repeat(a: Path, b: Path) -> dict:
    """The ``repeat`` comparison of run folders ``a`` and ``b`` (see the module docstring).

    Raises:
        ValueError: a folder without ``log/scalars/``.
    """
    series = {}
    for name, run in (("a", Path(a)), ("b", Path(b))):
        root = run / "log" / "scalars"
        if not root.is_dir():
            raise ValueError(f"{run}: no log/scalars/ (not a run folder)")
        series[name] = {str(f.relative_to(root)): f for f in sorted(root.rglob("*.csv")) if f.parent.name != "time"}
    both = sorted(set(series["a"]) & set(series["b"]))
    out = {"series": len(both), "identical": 0, "rows_compared": 0, "last_cycle_compared": None,
           "only_in": {k: sorted(set(v) - set(series["b" if k == "a" else "a"])) for k, v in series.items()},
           "differences": {}}
    for key in both:
        rows_a, rows_b = (series[k][key].read_text().splitlines() for k in ("a", "b"))
        n = min(len(rows_a), len(rows_b))
        out["rows_compared"] += n
        first = next((i for i in range(n) if rows_a[i] != rows_b[i]), None)
        if first is None:
            out["identical"] += 1
        else:
            out["differences"][key] = {"row": first, "a": rows_a[first], "b": rows_b[first]}
        if n and key == "train/success.csv":
            out["last_cycle_compared"] = int(float(rows_a[n - 1].split(",")[0]))
    return out


def print_repeat(out: dict) -> None:
    print(f"{out['identical']} of {out['series']} series identical over {out['rows_compared']} rows "
          f"(to cycle {out['last_cycle_compared']})")
    for key, d in out["differences"].items():
        print(f"  {key}: row {d['row']}: {d['a']!r} against {d['b']!r}")
    for k, names in out["only_in"].items():
        if names:
            print(f"  only in {k}: {', '.join(names)}")


def print_ship(out: dict) -> None:
    for task, fig in out.items():
        print(f"### {task}\n\n| seed | best per-cycle test | at cycle | whole budget | shipped |\n|---|---|---|---|---|")
        for seed, c in fig["candidates"].items():
            print(f"| {seed} | {_cell(c['test'])} | {_cell(c['cycle'])} | {'yes' if c['complete'] else 'no'} "
                  f"| {'yes' if str(fig['seed']) == seed else ''} |")
        if fig["seed"] is None:
            print(f"\n{fig['reason']}\n")
            continue
        unfinished = sum(not c["complete"] for c in fig["candidates"].values())
        print(f"\n{fig['export']}\n" + ("" if fig["all_complete"] else
              f"provisional: {unfinished} of {len(fig['candidates'])} runs have not finished their budget\n"))


def _paper_cell(task: str) -> str:
    line = PAPER_BBOX_HGG.get(task)
    if line is None:
        return "-"
    sym = {">=": ">= ", ">": "> ", "~": "~"}
    return " / ".join(f"{sym[r]}{v:.2f}" for v, r in (line[n] for n in TOLERANCES))


def print_summary(out: dict) -> None:
    for task, methods in out["tasks"].items():
        print(f"### {task}  (paper, Bbox-HGG N = 0 / 2 / 4: {_paper_cell(task)})\n")
        print("| method | seeds | budget | best N0 / N2 / N4, mean (sd) | 95 % CI N0 | "
              "final N0 / N2 / N4, mean (sd) | 95 % CI N0 (final) | not counted | attempts lost and started again |")
        print("|---|---|---|---|---|---|---|---|---|")
        for method, f in methods.items():
            cells = []
            for key in ("best", "final"):
                cells.append(" / ".join(f"{_cell(f[key][f'N{n}'])} ({_cell(f['sd'][key][f'N{n}'])})"
                                        for n in TOLERANCES))
            ci = lambda c: "-" if c is None else f"[{c[0]:.2f}, {c[1]:.2f}]"  # noqa: E731
            nc = ", ".join(f"{s}: {r}" for s, r in f["not_counted"].items()) or "-"
            print(f"| {method} | {len(f['seeds'])} | {f['budget_cycles']} | {cells[0]} | {ci(f['ci95_N0'])} | "
                  f"{cells[1]} | {ci(f['ci95_N0_final'])} | {nc} | {f['lost_attempts']} |")
        print()
        print("| method | seed | cycles | best N0 / N2 / N4 | best checkpoint | final N0 / N2 / N4 | counted |")
        print("|---|---|---|---|---|---|---|")
        for method, rows in out["seeds"][task].items():
            for r in rows:
                b = " / ".join(_cell(r["best"][f"N{n}"]) for n in TOLERANCES) if r["best"] else "-"
                fi = " / ".join(_cell(r["final"][f"N{n}"]) for n in TOLERANCES) if r["final"] else "-"
                print(f"| {method} | {r['seed']} | {r['last_cycle']} / {r['budget_cycles']} | {b} | "
                      f"{r.get('best_checkpoint') or '-'} | {fi} | {'yes' if r['counted'] else r['reason']} |")
        print()


# --- diagnosis: the live diagnosis series of an A/B's runs ------------------------------------------------------
def _nearest_before(series: dict[int, float], cycle: int):
    keys = [c for c in series if c <= cycle]
    return series[max(keys)] if keys else None


def diagnosis_rows(run: Path) -> list[dict]:
    """One row per ``diagnosis/cycle<n>.json`` of a run folder (see the module docstring)."""
    test, untouched = read_scalar(run, "test/success"), read_scalar(run, "test/outcome_untouched")
    rows = []
    for f in sorted((run / "diagnosis").glob("cycle*.json")):
        d = json.loads(f.read_text())
        checkpoints = d.get("checkpoints", {})
        if not checkpoints:
            continue
        last = checkpoints[max(checkpoints, key=lambda k: checkpoints[k].get("cycle", -1))]
        critic, replay, moved = last.get("critic", {}), last.get("replay", {}), last.get("moved_since", {})
        allg, parked, crossing = critic.get("all", {}), critic.get("parked", {}), critic.get("crossing_success", {})
        cycle = int(last.get("cycle", -1))
        row = {
            "cycle": cycle, "test": _nearest_before(test, cycle), "test_untouched": _nearest_before(untouched, cycle),
            "episodes": allg.get("episodes"), "parked_episodes": parked.get("episodes"),
            "q_pi_minus_still": allg.get("q_pi_minus_still"), "still_preferred": allg.get("still_preferred"),
            "still_preferred_parked": parked.get("still_preferred"),
            "her_goal_is_start": replay.get("her_goal_is_start"),
            "untouched_rows": replay.get("untouched_rows"), "untouched_buffer": replay.get("untouched_buffer"),
            "newest_rows": replay.get("newest_rows"), "newest_buffer": replay.get("newest_buffer"),
            "actor_moved": moved.get("actor"), "critic_moved": moved.get("critic"),
            "q0_bias_parked": _bias(parked), "q0_bias_crossing": _bias(crossing),
        }
        rows.append({**row, "state": diagnosis_state(row)})
    return rows


def _bias(group: dict) -> float | None:
    """``Q(s_0, pi(s_0))`` minus the true discounted return of a group of a sample's episodes, None if it has none."""
    if not group.get("episodes") or group.get("q0_pi") is None or group.get("return") is None:
        return None
    return group["q0_pi"] - group["return"]


def diagnosis_state(row: dict) -> str | None:
    """What the sampled policy does: ``parked`` (more than half of the sample's episodes left the puck untouched),
    else ``succeeding`` (the nearest per-cycle test at least 0.5) or ``failing``; None without the figures.

    Examples:
        >>> diagnosis_state({"episodes": 20, "parked_episodes": 11, "test": 0.0})
        'parked'
        >>> diagnosis_state({"episodes": 20, "parked_episodes": 0, "test": 0.5})
        'succeeding'
    """
    if not row.get("episodes") or row.get("parked_episodes") is None:
        return None
    if row["parked_episodes"] > row["episodes"] / 2:
        return "parked"
    if row.get("test") is None:
        return None
    return "succeeding" if row["test"] >= 0.5 else "failing"


GROUP_FIGURES = ("q_pi_minus_still", "still_preferred", "q0_bias_parked", "q0_bias_crossing", "her_goal_is_start",
                 "untouched_draw_ratio", "newest_draw_ratio", "actor_moved", "critic_moved")


def _ratio(rows_share, buffer_share):
    return rows_share / buffer_share if rows_share is not None and buffer_share else None


def diagnosis_groups(runs: dict, from_cycle: int = 0) -> dict:
    """Per arm and :func:`diagnosis_state`: the number of samples and seeds, and each of :data:`GROUP_FIGURES`'
    mean over the samples that have it (None if none); samples of cycles before ``from_cycle`` are left out."""
    out: dict = {}
    for arm, seeds in runs.items():
        by_state: dict = {}
        for seed, rows in seeds.items():
            for r in rows:
                if r.get("state") is None or r["cycle"] < from_cycle:
                    continue
                r = dict(r, untouched_draw_ratio=_ratio(r["untouched_rows"], r["untouched_buffer"]),
                         newest_draw_ratio=_ratio(r["newest_rows"], r["newest_buffer"]))
                by_state.setdefault(r["state"], []).append((seed, r))
        out[arm] = {state: {"samples": len(items), "seeds": sorted({s for s, _ in items}, key=_seed_order),
                            **{k: _mean([r[k] for _, r in items if r.get(k) is not None]) for k in GROUP_FIGURES}}
                    for state, items in sorted(by_state.items())}
    return out


CHURN_LEVEL, CHURN_DROP, CHURN_TESTS = 0.8, 0.3, 20


def churn(run: Path) -> dict:
    """How much a run's per-cycle tests (``test/success``) swing once it has learnt.

    ``first_at_level``: the first cycle with a test at ``CHURN_LEVEL`` or above (None if none); ``tests_after``
    and ``drops``: the tests after it, and those of them at least ``CHURN_DROP`` below the best test before them;
    ``late_swing``: the mean ``|test_k - test_(k-1)|`` over the last ``CHURN_TESTS`` tests (None with fewer than 2).
    """
    test = read_scalar(run, "test/success")
    best, first, after, drops = -1.0, None, 0, 0
    for c in sorted(test):
        if first is not None:
            after += 1
            drops += test[c] <= best - CHURN_DROP
        elif test[c] >= CHURN_LEVEL:
            first = c
        best = max(best, test[c])
    late = [test[c] for c in sorted(test)[-CHURN_TESTS:]]
    return {"first_at_level": first, "tests_after": after, "drops": drops,
            "late_swing": _mean(abs(a - b) for a, b in zip(late[1:], late)) if len(late) > 1 else None}


def diagnosis(folder: Path, from_cycle: int = 0) -> dict:
    """``{"runs": {arm: {seed: rows}}, "groups": diagnosis_groups(runs, from_cycle), "churn": {arm: {seed:
    churn(run)}}, "groups_from_cycle": from_cycle}`` of an A/B folder's diagnosis series.

    Raises:
        ValueError: no run folder with a ``diagnosis/`` series.
    """
    out: dict = {}
    swings: dict = {}
    for arm in sorted(p for p in Path(folder).iterdir() if p.is_dir()):
        for run in sorted((r for r in arm.iterdir() if r.name.startswith("seed")), key=_seed_key):
            seed = run.name.removeprefix("seed")
            rows = diagnosis_rows(run) if (run / "diagnosis").is_dir() else []
            if rows:
                out.setdefault(arm.name, {})[seed] = rows
            if (run / "log").is_dir():
                swings.setdefault(arm.name, {})[seed] = churn(run)
    if not out:
        raise ValueError(f"no <arm>/seed<k>/diagnosis/cycle<n>.json in {folder} (recipes/sweeps/diagnose_live.sh)")
    return {"runs": out, "groups": diagnosis_groups(out, from_cycle), "groups_from_cycle": from_cycle, "churn": swings}


def print_diagnosis(out: dict) -> None:
    print("| arm | seed | cycle | state | test | test untouched | Q(pi) - Q(still) | still preferred (all / parked) | "
          "Q(s0) - return (parked / crossing) | HER goal = start | untouched rows (buffer) | newest rows (buffer) | "
          "actor / critic moved |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    for arm, seeds in out["runs"].items():
        for seed, rows in seeds.items():
            for r in rows:
                print(f"| {arm} | {seed} | {r['cycle']} | {r['state'] or '-'} | {_cell(r['test'])} | "
                      f"{_cell(r['test_untouched'])} | {_cell(r['q_pi_minus_still'], 3)} | "
                      f"{_cell(r['still_preferred'])} / {_cell(r['still_preferred_parked'])} | "
                      f"{_cell(r['q0_bias_parked'], 1)} / {_cell(r['q0_bias_crossing'], 1)} | "
                      f"{_cell(r['her_goal_is_start'], 3)} | "
                      f"{_cell(r['untouched_rows'], 3)} ({_cell(r['untouched_buffer'])}) | "
                      f"{_cell(r['newest_rows'], 3)} ({_cell(r['newest_buffer'], 3)}) | "
                      f"{_cell(r['actor_moved'], 4)} / {_cell(r['critic_moved'], 4)} |")
    print()
    if out["groups_from_cycle"]:
        print(f"Samples from cycle {out['groups_from_cycle']} on:")
        print()
    print("| arm | state | samples (seeds) | Q(pi) - Q(still) | still preferred | Q(s0) - return (parked / crossing) | "
          "HER goal = start | draw ratio untouched / newest | actor / critic moved |")
    print("|---|---|---|---|---|---|---|---|---|")
    for arm, states in out["groups"].items():
        for state, g in states.items():
            print(f"| {arm} | {state} | {g['samples']} ({len(g['seeds'])}) | {_cell(g['q_pi_minus_still'], 3)} | "
                  f"{_cell(g['still_preferred'])} | {_cell(g['q0_bias_parked'], 1)} / {_cell(g['q0_bias_crossing'], 1)} | "
                  f"{_cell(g['her_goal_is_start'], 3)} | {_cell(g['untouched_draw_ratio'], 3)} / "
                  f"{_cell(g['newest_draw_ratio'], 2)} | {_cell(g['actor_moved'], 4)} / {_cell(g['critic_moved'], 4)} |")
    print()
    print(f"| arm | seed | first test >= {CHURN_LEVEL} | tests after it | of them >= {CHURN_DROP} below the best before | "
          f"mean swing, last {CHURN_TESTS} tests |")
    print("|---|---|---|---|---|---|")
    for arm, seeds in out["churn"].items():
        for seed, c in seeds.items():
            print(f"| {arm} | {seed} | {c['first_at_level'] if c['first_at_level'] is not None else 'never'} | "
                  f"{c['tests_after']} | {c['drops']} | {_cell(c['late_swing'], 3)} |")


def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0],
                                 epilog="python recipes/benchmark.py <subcommand> -h: its arguments")
    sub = ap.add_subparsers(dest="command", required=True)
    p_ab = sub.add_parser("ab", help="an A/B of configs: <folder>/<arm>/seed<k>/ run folders",
                          description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p_ab.add_argument("folder", type=Path, nargs="?", default=None,
                      help="the A/B's results folder (its sub-folders are the arms)")
    p_ab.add_argument("--arm", action="append", default=None, metavar="NAME=FOLDER",
                      help="instead of a folder: an arm and its folder of seed<k> run folders (repeat it), e.g. "
                           "--arm before=results/explorations/<task>/<config> --arm after=results/ab/<task>/ddpg")
    p_ab.add_argument("--chosen", default=None, metavar="ARM",
                      help="the arm chosen elsewhere, marked instead of the rule's choice (a later step running an "
                           "A/B's choice on another task: ab results/ab/FetchSlideObstacle --chosen ddpg)")
    p_ab.add_argument("--complete", type=int, default=None, metavar="N",
                      help="exit 1 unless every arm has N seeds that ran their whole budget and have eval-best.json "
                           "(before a sweep that uses the A/B's choice)")
    p_sum = sub.add_parser("summary", help="the protocol's tables: <folder>/<task>/<method>/seed<k>/ run folders",
                           description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p_sum.add_argument("folder", type=Path, nargs="?", default=Path("results/benchmark"))
    p_sum.add_argument("--eval-seed", type=int, default=PROTOCOL_EVAL_SEED,
                       help="the held-out evaluation's seed (default: the protocol's)")
    p_sum.add_argument("--episodes", type=int, default=PROTOCOL_EPISODES,
                       help="the fewest held-out episodes an evaluation counts with")
    p_diag = sub.add_parser("diagnosis", help="the live diagnosis series of an A/B: <folder>/<arm>/seed<k>/diagnosis/",
                            description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p_diag.add_argument("folder", type=Path)
    p_diag.add_argument("--from-cycle", type=int, default=0, metavar="C",
                        help="group only the samples of cycle C on (e.g. past the untrained first cycles)")
    p_choice = sub.add_parser("choice", help="the config the learner A/Bs chose: the first's folder, the second's",
                              description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p_choice.add_argument("first", type=Path)
    p_choice.add_argument("second", type=Path, nargs="?", default=None)
    p_choice.add_argument("third", type=Path, nargs="?", default=None)
    p_ship = sub.add_parser("ship", help="the seed and checkpoint each task ships: <folder>/<task>/<method>/seed<k>/",
                            description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p_ship.add_argument("folder", type=Path, nargs="?", default=Path("results/benchmark"))
    p_ship.add_argument("--method", default="bbox_hgg", help="the method whose runs ship (default: bbox_hgg)")
    p_same = sub.add_parser("same_learning", help="does a changed config learn as before? --before ... --after ...",
                            description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p_same.add_argument("--before", type=Path, action="append", required=True,
                        help="a folder of seed<k> runs of the config before the change (repeat it: pooled)")
    p_same.add_argument("--after", type=Path, action="append", required=True,
                        help="a folder of seed<k> runs of the changed config (repeat it: pooled)")
    p_same.add_argument("--seeds", type=int, default=3, help="the after seeds the check needs (default 3)")
    p_rep = sub.add_parser("repeat", help="does one run folder repeat another's logs (all but time/), row by row?",
                           description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p_rep.add_argument("a", type=Path)
    p_rep.add_argument("b", type=Path)
    args = ap.parse_args(argv)
    compute, show, last = {                 # subcommand -> (its figures, its tables, its JSON line)
        "ab": (lambda: ab(args.folder, arms=_named_folders(args.arm), chosen=args.chosen), print_ab,
               lambda out: out["arms"]),
        "summary": (lambda: summary(args.folder, args.eval_seed, args.episodes), print_summary,
                    lambda out: out["tasks"]),
        "diagnosis": (lambda: diagnosis(args.folder, args.from_cycle), print_diagnosis, lambda out: out),
        "choice": (lambda: choice(args.first, args.second, args.third), print_choice, lambda out: out),
        "ship": (lambda: ship(args.folder, args.method), print_ship, lambda out: out),
        "same_learning": (lambda: same_learning(args.before, args.after, args.seeds), print_same_learning,
                          lambda out: out),
        "repeat": (lambda: repeat(args.a, args.b), print_repeat, lambda out: out),
    }[args.command]
    try:
        out = compute()
    except (ValueError, FileNotFoundError) as e:
        raise SystemExit(str(e)) from None
    show(out)
    print(json.dumps(last(out)))
    if args.command == "ab":
        if why := incomplete(out["arms"], args.complete or 0):
            print(f"the A/B is not complete: {why}", file=sys.stderr)
            raise SystemExit(1)
    return out


if __name__ == "__main__":
    main(sys.argv[1:])
