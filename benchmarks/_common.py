"""Shared helpers of the benchmarks: machine description (CPU model, torch's CPU capability, the host's load during
the run), interleaved timing rounds, the final JSON line.

The load is measured from the import of this module (the benchmark's start) to the :func:`machine` call (its
end): the 1-minute load average at both ends, and ``other_busy_cores``, the cores other processes kept busy
meanwhile (the host's busy time from ``/proc/stat`` less this process's and its children's CPU time, over the
wall-clock time). A figure taken with ``other_busy_cores`` well above 0 shared the CPU with something else.
``--wait-idle`` style waiting is offered by :func:`wait_for_idle`.

Importing this module puts this checkout's root first on ``sys.path``: a benchmark measures the ``bbhgg`` of the
checkout it lies in, installed or not (and not another copy an environment may have installed).
"""
from __future__ import annotations

import json
import os
import platform
import statistics
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path[:1]:
    sys.path.insert(0, str(ROOT))


def _host_busy_seconds() -> float | None:
    """Seconds of CPU time the whole host spent busy since boot (``/proc/stat``), or None off Linux."""
    try:
        with open("/proc/stat") as f:
            fields = f.readline().split()[1:]
        ticks = [int(x) for x in fields]
        idle = ticks[3] + (ticks[4] if len(ticks) > 4 else 0)      # idle + iowait
        return (sum(ticks[:8]) - idle) / os.sysconf("SC_CLK_TCK")
    except (OSError, ValueError, IndexError):
        return None


def _own_cpu_seconds() -> float:
    t = os.times()
    return t.user + t.system + t.children_user + t.children_system


_START = (time.perf_counter(), _host_busy_seconds(), _own_cpu_seconds(), os.getloadavg()[0])


def host_load() -> dict:
    """The host's load since this module was imported: load averages at both ends, other processes' busy cores."""
    wall = time.perf_counter() - _START[0]
    busy = _host_busy_seconds()
    out = {"loadavg_1min_start": round(_START[3], 2), "loadavg_1min_end": round(os.getloadavg()[0], 2),
           "wall_seconds": round(wall, 1)}
    if busy is not None and _START[1] is not None and wall > 0:
        own = _own_cpu_seconds() - _START[2]
        out["other_busy_cores"] = round(max(0.0, (busy - _START[1]) - own) / wall, 2)
    return out


def wait_for_idle(max_wait: float = 600.0, threshold: float = 0.3, interval: float = 5.0) -> float:
    """Wait until other processes keep at most ``threshold`` cores busy over ``interval`` seconds (or until
    ``max_wait`` seconds have passed); returns the busy cores last measured."""
    deadline = time.perf_counter() + max_wait
    while True:
        b0, t0 = _host_busy_seconds(), time.perf_counter()
        if b0 is None:
            return float("nan")
        time.sleep(interval)
        busy = (_host_busy_seconds() - b0) / (time.perf_counter() - t0)
        if busy <= threshold or time.perf_counter() >= deadline:
            return busy


def cpu_capability() -> dict:
    """torch's CPU capability (the vector width ATen dispatches to) and the dtype bbhgg chooses for speed."""
    import torch

    from bbhgg._precision import fast_dtype, native_bf16

    return {"torch_cpu_capability": torch.backends.cpu.get_cpu_capability(), "native_bf16": native_bf16(),
            "fast_dtype": str(fast_dtype()).replace("torch.", ""), "torch": torch.__version__}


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
    return {"cpu": cpu, "cores": os.cpu_count(), "python": platform.python_version(), **cpu_capability(),
            "load": host_load()}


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
