"""Fig. 8-style learning curves (median and 25-75 % band over the seeds logged at each step) and Fig. 9-style bars.

It collects every run folder below ``runs`` (a folder with ``config.json`` and a TorchRL CSV log), groups them
by (task, label), the label being the run folder's parent folder name (``runs/<task>/<method or ablation>/seed<k>``,
as the authors' plot script did), and writes ``<out>/curves-<task>.png`` (``metric`` per episode, one line per method) and
``<out>/bars-<task>.png`` (test success at each tolerance N from ``eval-<tag>.json``, mean and std over seeds),
``<out>/curves-<task>-<metric>.png`` for each of ``extra_metrics`` (``/`` -> ``_``),
plus ``<out>/summary.json`` with the numbers drawn. The bars carry the paper's Bbox-HGG figures
(:data:`bbhgg.train.paper.PAPER_BBOX_HGG`, paper Fig. 9) as black marks.

    python recipes/plot.py runs=[runs] out=docs/figures
"""
from __future__ import annotations

import json
from collections import defaultdict
from pathlib import Path

import hydra
import matplotlib
import numpy as np
from omegaconf import DictConfig

from bbhgg.train.paper import PAPER_BBOX_HGG
from bbhgg.train.run_logs import read_scalar, run_folders

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402


def colours(labels) -> dict:
    """One colour per label, distinct up to 20 labels (tab10, or tab20 past 10): the default cycle repeats after 10,
    and a task with a dozen ablations then draws two of them alike."""
    labels = sorted(set(labels))
    cmap = plt.get_cmap("tab10" if len(labels) <= 10 else "tab20")
    return {label: cmap(i % cmap.N) for i, label in enumerate(labels)}


def find_runs(roots) -> list[Path]:
    return run_folders(*roots)


def read_metric(run: Path, metric: str) -> tuple[np.ndarray, np.ndarray]:
    data = read_scalar(run, metric)   # a resumed run may repeat a step: the last value is kept
    steps = np.array(sorted(data))
    return steps, np.array([data[s] for s in steps])


def aggregate(curves: list[tuple[np.ndarray, np.ndarray]]) -> dict:
    """Median and 25-75 % band over seeds at every logged step of any seed, over the seeds logged there.

    Seeds run for different budgets: the curve goes on to the longest, over fewer seeds past the shorter ones
    (``seeds_per_step``), rather than stopping where the shortest stops.

    Example:
        >>> a = aggregate([(np.array([2, 4]), np.array([0.0, 1.0])), (np.array([2, 4, 6]), np.array([1.0, 0.5, 0.8]))])
        >>> a["steps"].tolist(), a["median"].tolist(), a["seeds_per_step"].tolist()
        ([2, 4, 6], [0.5, 0.75, 0.8], [2, 2, 1])
    """
    steps = np.unique(np.concatenate([c[0] for c in curves]))
    ys = np.full((len(curves), len(steps)), np.nan)
    for i, (s, y) in enumerate(curves):
        ys[i, np.searchsorted(steps, s)] = y
    return {"steps": steps, "median": np.nanmedian(ys, 0), "q25": np.nanpercentile(ys, 25, 0),
            "q75": np.nanpercentile(ys, 75, 0), "seeds_per_step": np.isfinite(ys).sum(0)}


def curves_figure(task: str, metric: str, groups: dict, summary: dict, path: Path, primary: bool) -> None:
    """One Fig. 8-style figure: ``metric`` per episode, median and 25-75 % band over seeds, one line per method.

    A method's line is solid up to the last step all its seeds logged, thin past it (:func:`aggregate`).
    The primary metric's numbers go to ``summary[task][method]``, another's to ``summary[task][method][metric]``.
    """
    fig, ax = plt.subplots(figsize=(6, 4))
    colour = colours(m for t, m in groups if t == task)
    for (t, method), runs in sorted(groups.items()):
        if t != task:
            continue
        curves = [read_metric(r, metric) for r, _ in runs]
        curves = [c for c in curves if len(c[0])]
        if not curves:
            continue
        a = aggregate(curves)
        steps, count = a["steps"] * runs[0][1]["episodes"], a["seeds_per_step"]
        med, lo, hi = a["median"], a["q25"], a["q75"]
        full = count == len(curves)
        end = int(np.flatnonzero(full)[-1]) + 1 if full.any() else 0     # the last step all seeds logged, + 1
        ax.plot(steps[:end], med[:end], label=f"{method} ({len(curves)} seeds)", color=colour[method])
        if end < len(steps):                                              # past it: fewer seeds
            ax.plot(steps[max(end - 1, 0):], med[max(end - 1, 0):], color=colour[method], linewidth=0.7,
                    label=None if end else f"{method} ({len(curves)} seeds)")
        ax.fill_between(steps, lo, hi, alpha=0.25, color=colour[method])
        numbers = {"episodes": steps.tolist(), "median": med.tolist(), "q25": lo.tolist(), "q75": hi.tolist(),
                   "seeds": len(curves), "seeds_per_step": count.tolist()}
        entry = summary.setdefault(task, {}).setdefault(method, {})
        if primary:
            entry.update(numbers)
        else:
            entry[metric] = numbers
    ax.set_xlabel("episodes")
    ax.set_ylabel(metric)
    ax.set_ylim(-0.02, 1.02)
    ax.set_title(task)
    ax.legend(loc="upper left", fontsize=8)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


@hydra.main(config_path="conf", config_name="plot", version_base="1.3")
def main(pcfg: DictConfig) -> dict:
    roots = [hydra.utils.to_absolute_path(r) for r in pcfg.runs]
    out = Path(hydra.utils.to_absolute_path(pcfg.out))
    out.mkdir(parents=True, exist_ok=True)
    groups: dict = defaultdict(list)
    for run in find_runs(roots):
        cfg = json.loads((run / "config.json").read_text())
        # the label is the run's parent folder (runs/<task>/<label>/seed<k>), so ablations get their own curve
        groups[(cfg["task"]["name"], run.parent.name)].append((run, cfg))
    summary = {}
    metrics = [pcfg.metric] + list(pcfg.get("extra_metrics") or [])
    for task in sorted({t for t, _ in groups}):
        bars = {}
        for metric in metrics:
            name = f"curves-{task}.png" if metric == pcfg.metric else f"curves-{task}-{metric.replace('/', '_')}.png"
            curves_figure(task, metric, groups, summary, out / name, primary=metric == pcfg.metric)
        for (t, method), runs in sorted(groups.items()):
            if t != task:
                continue
            evals = [json.loads((r / f"eval-{pcfg.tag}.json").read_text()) for r, _ in runs
                     if (r / f"eval-{pcfg.tag}.json").exists()]
            if evals:
                keys = sorted(k for k in evals[0] if k.startswith("success_N"))
                bars[method] = {k: (float(np.mean([e[k] for e in evals])), float(np.std([e[k] for e in evals])))
                                for k in keys}
                summary.setdefault(task, {}).setdefault(method, {})["eval"] = bars[method]
        if bars:
            fig, ax = plt.subplots(figsize=(8.5, 4))
            keys = sorted({k for v in bars.values() for k in v}, key=lambda k: int(k[9:]))
            width = 0.8 / len(bars)
            colour = colours(bars)
            for i, (method, v) in enumerate(sorted(bars.items())):
                x = np.arange(len(keys)) + i * width
                ax.bar(x, [v[k][0] for k in keys], width, yerr=[v[k][1] for k in keys], label=method, capsize=3,
                       color=colour[method])
            paper = PAPER_BBOX_HGG.get(task, {})
            marks = [(j, paper[int(k[9:])]) for j, k in enumerate(keys) if int(k[9:]) in paper]
            for m, (j, (value, rel)) in enumerate(marks):
                ax.hlines(value, j - width / 2, j + 0.8 - width / 2, colors="k", linewidths=2,
                          label="paper Bbox-HGG (Fig. 9)" if m == 0 else None)
                ax.annotate(f"{rel}{value:.2f}", (j + 0.8 - width / 2, value), fontsize=7, va="bottom", ha="right")
            if marks:
                summary.setdefault(task, {})["paper_bbox_hgg"] = {f"success_N{n}": list(v) for n, v in paper.items()}
            ax.set_xticks(np.arange(len(keys)) + 0.4 - width / 2, [f"N = {k[9:]}" for k in keys])
            ax.set_ylabel("test success")
            ax.set_ylim(0, 1.05)
            ax.set_title(f"{task}: success with at most N contact steps")
            # outside the axes, so that it covers neither a bar nor a paper mark
            ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0)
            fig.tight_layout()
            fig.savefig(out / f"bars-{task}.png", dpi=120)
            plt.close(fig)
    (out / "summary.json").write_text(json.dumps(summary, indent=1))
    print(f"{len(groups)} (task, method) groups from {sum(len(v) for v in groups.values())} runs -> {out}")
    return summary


if __name__ == "__main__":
    main()
