"""Shared helpers of the benchmarks: machine description, interleaved timing rounds, the final JSON line."""
from __future__ import annotations

import json
import os
import platform
import statistics
import time


def machine() -> dict:
    cpu = platform.processor() or ""
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    cpu = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    return {"cpu": cpu, "cores": os.cpu_count(), "python": platform.python_version()}


def timed(fn, repeat: int) -> float:
    """Seconds per call of ``fn`` over ``repeat`` calls."""
    t0 = time.perf_counter()
    for _ in range(repeat):
        fn()
    return (time.perf_counter() - t0) / repeat


def interleaved(variants: dict, repeat: int, rounds: int) -> dict:
    """Median seconds per call of each variant, the variants timed round-robin so they share the host's speed."""
    samples = {k: [] for k in variants}
    for _ in range(rounds):
        for k, fn in variants.items():
            samples[k].append(timed(fn, repeat))
    return {k: statistics.median(v) for k, v in samples.items()}


def emit(figures: dict) -> None:
    print(json.dumps(figures, sort_keys=True), flush=True)
