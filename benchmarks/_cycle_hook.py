"""Runs ``recipes/train.py`` with clocks around its stages (used by ``cycle_cost.py``; works at older revisions).

    python benchmarks/_cycle_hook.py OUT.json recipes/train.py task=... method=...

Patched before the recipe imports them (each only where the revision has it): ``FetchObstacleEnv._step``
(physics + the render inside it) and ``render_pixels`` (render), ``BboxEncoderTransform._call`` (encoder),
``TransformedEnv._step`` (the base env plus all transforms: transforms = that - env step - encoder),
``ddpg_update`` (updates), ``HGGSampler.match`` (HGG), ``save_checkpoint`` (checkpoint). At every logged
``time/wall_clock`` (one per cycle) the running totals are snapshotted with the cycle, so that ``cycle_cost.py``
can drop the warm-up cycle. Writes ``{"snapshots": [{"cycle", "totals"}, ...]}`` to OUT.json at exit.
"""
from __future__ import annotations

import atexit
import json
import runpy
import sys
import time

TOTALS: dict[str, float] = {}
INSIDE: set[str] = set()
SNAPSHOTS: list[dict] = []


def wrap(owner, name: str, stage: str) -> None:
    fn = getattr(owner, name, None)
    if fn is None:
        return

    def run(*a, **k):
        t0 = time.perf_counter()
        nested = stage in INSIDE
        INSIDE.add(stage)
        try:
            return fn(*a, **k)
        finally:
            if not nested:
                INSIDE.discard(stage)
                dt = time.perf_counter() - t0
                TOTALS[stage] = TOTALS.get(stage, 0.0) + dt
                if stage == "render" and "env_step" in INSIDE:      # the render inside a step
                    TOTALS["render_in_step"] = TOTALS.get("render_in_step", 0.0) + dt

    setattr(owner, name, run)


def main() -> None:
    out, script, overrides = sys.argv[1], sys.argv[2], sys.argv[3:]
    import bbhgg.train as train_pkg
    import bbhgg.train.update as update
    from bbhgg.envs.fetch import FetchObstacleEnv
    from bbhgg.hgg import sampler
    from bbhgg.transforms import perception
    from torchrl.envs import TransformedEnv
    from torchrl.record.loggers import CSVLogger

    wrap(FetchObstacleEnv, "_step", "env_step")
    wrap(FetchObstacleEnv, "render_pixels", "render")
    wrap(perception.BboxEncoderTransform, "_call", "encoder")
    wrap(TransformedEnv, "_step", "transformed_step")
    wrap(update, "ddpg_update", "updates")
    wrap(train_pkg, "ddpg_update", "updates")
    wrap(sampler.HGGSampler, "match", "hgg")
    wrap(train_pkg, "save_checkpoint", "checkpoint")
    import importlib
    for module, name, stage in (("bbhgg.train.learner", "ddpg_update", "updates"),        # where each revision
                                ("bbhgg.train.checkpoint", "save_checkpoint", "checkpoint")):  # calls them from
        try:
            wrap(importlib.import_module(module), name, stage)
        except ImportError:
            pass
    log_scalar = CSVLogger.log_scalar

    def snapshot(self, name, value, step=None, *a, **k):
        if name == "time/wall_clock":
            SNAPSHOTS.append({"cycle": step, "wall_clock": float(value), "totals": dict(TOTALS)})
        return log_scalar(self, name, value, step, *a, **k)

    CSVLogger.log_scalar = snapshot

    def write():
        with open(out, "w") as f:
            json.dump({"snapshots": SNAPSHOTS}, f)

    atexit.register(write)
    sys.argv = [script, *overrides]
    runpy.run_path(script, run_name="__main__")


if __name__ == "__main__":
    main()
