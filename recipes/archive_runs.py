"""Copy the small, plottable part of run folders into the repo (configs, CSV logs, evaluations; no checkpoints).

Run folders (``config.json`` + ``log/scalars/``, as ``recipes/train.py`` writes them) live under the git-ignored
``runs/``; their checkpoints are tens of MB. This copies, for every run folder below ``src``, its ``config.json``,
``starts.jsonl`` (each start's machine and versions), ``log/scalars/**/*.csv`` and ``eval-*.json`` below ``dst``
(default ``results/``), so that ``recipes/plot.py runs=[<dst>]`` redraws the figures from what is committed::

    python recipes/archive_runs.py runs/benchmark/FetchMovingObstacle

The folder names say what ran, never a free-form label:

* a run of a benchmark config (its run_dir ``runs/benchmark/<Task>/<method>/seed<k>``) keeps that path:
  ``results/benchmark/<Task>/<method>/seed<k>``;
* a run of a declared A/B (a sweep of ``recipes/sweeps/``, its run_dir ``runs/ab/<Task>/<arm>/seed<k>``, or
  ``runs/ab2/...`` for a second one) keeps that path too: ``results/ab/<Task>/<arm>/seed<k>``, the folder
  ``python recipes/benchmark.py ab`` reads;
* a run of a declared check (``recipes/sweeps/precision_check.sh``, its run_dir ``runs/precision/<Task>/<arm>/seed<k>``)
  keeps its path as well: ``results/precision/<Task>/<arm>/seed<k>``;
* any other run is an exploration: ``results/explorations/<Task>/<method>-<digest>/seed<k>``, the digest being
  the first 6 hex digits of the SHA-256 of its config without the seed, the budget and the execution settings
  (runs that differ only in those share a folder). Runs archived from one source folder stay together, under
  the digest of its first run (e.g. forks whose ``fork_from`` names each seed's own source run). ``results/explorations/INDEX.md`` lists every such folder with
  the values its config changes against the defaults of its task and method.

Files already in ``dst`` are overwritten (a resumed run's log grows); nothing in ``src`` is changed.
"""
from __future__ import annotations

import argparse
import functools
import hashlib
import json
import re
import shutil
from pathlib import Path

from bbhgg.train.config import EXECUTION, upgrade_saved
from bbhgg.train.run_logs import run_folders

CONF = Path(__file__).resolve().parent / "conf"
#: not part of what a run learns: left out of the digest (the seed and the execution settings, the budget included;
#: ``fork_from`` stays in: a fork starts from another run's weights)
_NOT_DIGESTED = ("seed", *(k for k in EXECUTION if k != "fork_from"))


def config_digest(config: dict) -> str:
    """6 hex digits naming what a run learns: its config without the seed, the budget and the execution settings.

    Examples:
        >>> a = {"seed": 1, "max_cycles": 9, "task": {"name": "FetchPush", "epochs": 5}, "method": {"eta": -2.0}}
        >>> config_digest(a) == config_digest({**a, "seed": 2, "max_cycles": 20, "task": {"name": "FetchPush"}})
        True
        >>> config_digest(a) == config_digest({**a, "method": {"eta": -3.0}})
        False
    """
    c = {k: v for k, v in config.items() if k not in _NOT_DIGESTED}
    c["task"] = {k: v for k, v in c.get("task", {}).items() if k != "epochs"}
    if c.get("fork_from"):
        c["fork_from"] = Path(str(c["fork_from"])).parent.name + "/" + Path(str(c["fork_from"])).name
    return hashlib.sha256(json.dumps(c, sort_keys=True, default=str).encode()).hexdigest()[:6]


def effective(config: dict) -> dict:
    """A run's ``config.json`` in today's fields: the defaults of its task and method, overridden by what it holds
    (a field added since takes its default; a knob removed since is dropped where it held its inert value and
    kept where it did not; the learner's rates, once top-level, go into ``learner``)."""
    d = upgrade_saved(json.loads(json.dumps(config)), strict=False)
    return _merge(_defaults(d["task"]["name"], d["method"]["name"]), d)


def _merge(base: dict, over: dict) -> dict:
    out = dict(base)
    for k, v in over.items():
        out[k] = _merge(base[k], v) if isinstance(v, dict) and isinstance(base.get(k), dict) else v
    return out


#: The top folders below runs/ of the declared sweeps (recipes/sweeps/): the protocol's, the A/Bs', the checks'.
DECLARED = r"benchmark|ab\d*|precision"


def target_of(run: Path, root: Path) -> Path:
    """Where ``run`` (below ``root``) goes below the results folder: see the module's docstring."""
    rel = run.relative_to(root)
    config = json.loads((run / "config.json").read_text())
    if re.fullmatch(DECLARED, rel.parts[0]):
        return rel
    task, method = config["task"]["name"], config["method"]["name"]
    return Path("explorations") / task / f"{method}-{config_digest(effective(config))}" / f"seed{config['seed']}"

PATTERNS = ("config.json", "starts.jsonl", "eval-*.json", "log/scalars/**/*.csv")


def archive(src: Path, dst: Path, root: Path) -> list[Path]:
    """Copy each run folder's small files below ``src`` to ``dst / <path relative to root>``; returns the copies."""
    src, root = src.resolve(), root.resolve()
    if not src.is_relative_to(root):
        raise ValueError(f"{src} is not below {root} (--root): its runs' paths below {dst} would be undefined")
    copied, groups = [], {}
    for run in run_folders(src):
        target = dst / target_of(run, root)
        if target.parts[len(dst.parts)] == "explorations":   # runs of one folder stay together; a folder of the
            group = groups.get(run.parent)                    # same config and seeds run with other code or files
            n = 1                                             # (the config cannot tell) gets ".2", ".3", ...
            while group is None:
                candidate = target.parent.with_name(target.parent.name + (f".{n}" if n > 1 else ""))
                if all(_same_run(candidate / r.name, r) for r in run_folders(run.parent)):
                    group = groups[run.parent] = candidate
                n += 1
            target = group / target.name
        for pattern in PATTERNS:
            for f in sorted(run.glob(pattern)):
                out = target / f.relative_to(run)
                out.parent.mkdir(parents=True, exist_ok=True)
                shutil.copy2(f, out)
                copied.append(out)
    return copied


def _same_run(target: Path, run: Path) -> bool:
    """Is ``target`` free, or an earlier copy of ``run`` (the same ``run_dir`` in its config)?"""
    if not (target / "config.json").exists():
        return True
    return json.loads((target / "config.json").read_text()).get("run_dir") == json.loads(
        (run / "config.json").read_text()).get("run_dir")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("src", nargs="+", type=Path, help="run folders or folders holding them")
    ap.add_argument("--dst", type=Path, default=Path("results"))
    ap.add_argument("--root", type=Path, default=Path("runs"), help="the src paths are kept relative to this")
    args = ap.parse_args()
    for src in args.src:
        if not src.exists():
            raise SystemExit(f"{src}: no such folder")
        try:
            copied = archive(src, args.dst, args.root)
        except ValueError as e:
            raise SystemExit(str(e)) from None
        size = sum(f.stat().st_size for f in copied)
        print(f"{src}: {len({f.parent for f in copied if f.name == 'config.json'})} runs, {len(copied)} files, "
              f"{size / 1024:.0f} KiB -> {args.dst}")
    if (args.dst / "explorations").is_dir():
        (args.dst / "explorations" / "INDEX.md").write_text(index(args.dst / "explorations"))


@functools.lru_cache(maxsize=None)
def _defaults_cached(task: str, method: str) -> str:
    return json.dumps(_compose(task, method))


def _defaults(task: str, method: str) -> dict:
    return json.loads(_defaults_cached(task, method))


def _compose(task: str, method: str) -> dict:
    """The config of ``task=<task> method=<method>`` with every other value at its default (hydra's composition)."""
    from hydra import compose, initialize_config_dir
    from omegaconf import OmegaConf

    from bbhgg.train.config import register_configs

    register_configs()
    with initialize_config_dir(str(CONF), version_base="1.3"):
        return OmegaConf.to_container(compose("train", overrides=[f"task={task}", f"method={method}"]), resolve=True)


def _changes(config: dict, defaults: dict, prefix: str = "") -> list[str]:
    out = []
    for k, v in config.items():
        if k in _NOT_DIGESTED or k == "epochs":
            continue
        d = defaults.get(k) if isinstance(defaults, dict) else None
        if isinstance(v, dict):
            out += _changes(v, d if isinstance(d, dict) else {}, f"{prefix}{k}.")
        elif k not in defaults or v != d:
            out.append(f"{prefix}{k}={v}")
    return out


def index(explorations: Path) -> str:
    """``INDEX.md`` of an explorations folder: per config folder, its seeds, budget and the values it changes."""
    rows = []
    for group in sorted(p for p in explorations.glob("*/*") if p.is_dir()):
        configs = [json.loads(c.read_text()) for c in sorted(group.glob("seed*/config.json"))]
        if not configs:
            continue
        c = effective(configs[0])
        seeds = sorted(int(x["seed"]) for x in configs)
        cycles = sorted({len((group / f"seed{x['seed']}" / "log/scalars/train/success.csv").read_text().splitlines())
                         for x in configs if (group / f"seed{x['seed']}" / "log/scalars/train/success.csv").exists()})
        changes = ", ".join(f"`{x}`" for x in _changes(c, _defaults(c["task"]["name"], c["method"]["name"]))) or "none"
        ran = sorted({str(Path(x.get("run_dir", "?")).parent) for x in configs})
        rows.append(f"| `{group.relative_to(explorations).as_posix()}` | {' '.join(map(str, seeds))} | "
                    f"{'-'.join(map(str, (cycles[0], cycles[-1]))) if cycles else '-'} | "
                    f"{', '.join(f'`{r}`' for r in ran)} | {changes} |")
    return ("# Explorations\n\nRuns of configs other than the benchmark configs (`recipes/conf/benchmark/`), written by\n"
            "`python recipes/archive_runs.py`: one folder per config (`<task>/<method>-<digest>`), one `seed<k>` per run.\n"
            "`ran in`: the run_dir the runs were trained in; the last column: what the config changes against the defaults\n"
            "of its task and method.\n\n"
            "| folder | seeds | cycles logged | ran in | changes |\n|---|---|---|---|---|\n" + "\n".join(rows) + "\n")


if __name__ == "__main__":
    main()
