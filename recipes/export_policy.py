"""Export a run's checkpoint as a policy-only folder: the actor's and the input normaliser's weights, the run's
config and the SHA-256 of the perception files it read, as JSON and safetensors (no pickle), with a manifest and
a PROVENANCE.md (``bbhgg.train.shipped``; docs/agents.md). Prints the folder and its size, then one JSON line.

    python recipes/export_policy.py run_dir=runs/FetchMovingObstacle/bbox_hgg/seed0 tag=best out=bbhgg/agents/FetchMovingObstacle
    python recipes/evaluate.py policy=bbhgg/agents/FetchMovingObstacle episodes=100
"""
from __future__ import annotations

import json
import os
import shlex
import sys
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("LP_NUM_THREADS", "0")

import hydra  # noqa: E402
from omegaconf import DictConfig  # noqa: E402

from bbhgg.train.shipped import PolicyError, export_policy  # noqa: E402


@hydra.main(config_path="conf", config_name="export_policy", version_base="1.3")
def main(ecfg: DictConfig) -> dict:
    if not isinstance(ecfg.overwrite, bool):
        raise SystemExit(f"overwrite must be true or false, got {ecfg.overwrite!r}")
    run_dir = Path(hydra.utils.to_absolute_path(str(ecfg.run_dir)))
    out = Path(hydra.utils.to_absolute_path(str(ecfg.out)))
    command = "python recipes/export_policy.py " + " ".join(shlex.quote(a) for a in sys.argv[1:])
    try:
        folder = export_policy(run_dir, str(ecfg.tag), out, command=command, overwrite=ecfg.overwrite,
                               actor=str(ecfg.get("actor", "tested")))
    except (PolicyError, ValueError) as e:
        raise SystemExit(str(e)) from None
    info = json.loads((folder / "policy.json").read_text())
    size = sum(p.stat().st_size for p in folder.iterdir())
    print(f"{info['task']} {info['method']} policy of {run_dir} {info['source']['checkpoint']} (cycle "
          f"{info['source']['cycle']}) -> {folder} ({size / 1e3:.0f} kB)")
    summary = {"out": str(folder), "task": info["task"], "method": info["method"], "run_dir": str(run_dir),
               "checkpoint": info["source"]["checkpoint"], "cycle": info["source"]["cycle"], "bytes": size}
    print(json.dumps(summary))
    return summary


if __name__ == "__main__":
    main()
