"""The learner's torch threads: the cores a worker's test leaves free (docs/design.md, "Speed").

With the per-cycle tests in a worker process (``eval_async``), the test takes one core for part of a cycle. While it
runs the learner keeps ``threads``; while it idles the learner takes every core of the process (the encoder's
convolutions and the updates' matrix products run about 1.5-1.8x faster on two cores than on one). That is done
only where the results do not depend on the thread count: :func:`thread_count_invariant` checks, once per process,
that the kernels the learner uses (linear layers forward and backward at the update's batch, the encoder's plain and
grouped convolutions) give bit-identical outputs on 1 and ``n`` threads on this CPU, in the learner's precision
(its linear layers also under bfloat16 autocast for a bfloat16 learner); else the thread count stays fixed, so a
run never depends on when its tests finish.

The free cores are also the host's and the worker's: a core that other processes keep busy (another run, a test
suite) or that the running test takes is not used, even below ``threads`` (where the kernels are thread-count
invariant, so this changes no result), because torch threads that share a core with another process wait for each
other at every parallel region
(on this project's 2-core host, beside two other runs: 1.2-1.6 s per DDPG update on two threads against 50 ms on
one). :class:`HostLoad` measures, from ``/proc``, how many cores processes outside this one and its children kept
busy over the last second or more.
"""
from __future__ import annotations

import functools
import os
import time

import torch

from bbhgg._precision import autocast

__all__ = ["IdleCoreThreads", "HostLoad", "thread_count_invariant", "available_cores"]

_TICK = os.sysconf("SC_CLK_TCK") if hasattr(os, "sysconf") else 100


def available_cores() -> int:
    """The cores this process may run on: its CPU affinity, capped by ``OMP_NUM_THREADS`` where that is set (how
    Ray, SLURM and other schedulers give a job its thread budget; a test suite running several trainers at once
    sets it to keep them from oversubscribing the machine)."""
    try:
        cores = len(os.sched_getaffinity(0))
    except AttributeError:            # not on Linux
        cores = os.cpu_count() or 1
    budget = os.environ.get("OMP_NUM_THREADS", "")
    return max(1, min(cores, int(budget))) if budget.strip().isdigit() else cores


@functools.lru_cache(maxsize=None)
def thread_count_invariant(threads: int, dtype: torch.dtype = torch.float32) -> bool:
    """Do 1 and ``threads`` torch threads give bit-identical results for the learner's kernels on this CPU, with
    its linear layers in ``dtype`` (float32, or bfloat16 autocast)?

    Examples:
        >>> thread_count_invariant(1), thread_count_invariant(1, torch.bfloat16)
        (True, True)
    """
    if threads <= 1:
        return True
    g = torch.Generator().manual_seed(0)
    x = torch.randn(256, 64, generator=g)
    w1, w2 = torch.randn(256, 64, generator=g), torch.randn(256, 256, generator=g)
    img = torch.rand(50, 3, 64, 64, generator=g)
    c1, c2 = torch.randn(40, 3, 3, 3, generator=g), torch.randn(80, 8, 3, 3, generator=g)

    def run() -> list[torch.Tensor]:
        a, b = w1.clone().requires_grad_(), w2.clone().requires_grad_()
        with autocast(dtype):
            y = torch.nn.functional.linear(torch.relu(torch.nn.functional.linear(x, a)), b)
        y.float().square().mean().backward()
        with torch.no_grad():   # the encoder's convs on a whole batch and on one of its chunks (conv_chunk)
            f = torch.relu(torch.nn.functional.conv2d(img, c1, stride=2))
            f4 = torch.nn.functional.conv2d(f[:4], c2, stride=2, groups=5)
            f = torch.nn.functional.conv2d(f, c2, stride=2, groups=5)
        return [y.detach(), a.grad, b.grad, f, f4]

    before = torch.get_num_threads()
    try:
        torch.set_num_threads(1)
        one = run()
        torch.set_num_threads(threads)
        many = run()
    finally:
        torch.set_num_threads(before)
    return all(torch.equal(u, v) for u, v in zip(one, many))


def _host_busy_seconds(cpus: set[int] | None = None) -> float | None:
    """CPU seconds the host's CPUs ``cpus`` (default: all) spent busy since boot (``/proc/stat``: all but idle and
    iowait, steal included), None off Linux."""
    try:
        with open("/proc/stat") as f:
            lines = f.read().splitlines()
        total = 0
        for line in lines:
            if not line.startswith("cpu"):
                break
            name, *fields = line.split()
            if (name != "cpu") if cpus is None else (name == "cpu" or int(name[3:]) not in cpus):
                continue
            ticks = [int(x) for x in fields[:8]]
            total += sum(ticks) - ticks[3] - ticks[4]
    except (OSError, ValueError):
        return None
    return total / _TICK


def _tree_cpu_seconds(root: int) -> float | None:
    """CPU seconds used so far by the live process ``root`` and its live descendants (``/proc/<pid>/stat``, the
    children from ``/proc/<pid>/task/<tid>/children``), None where ``/proc`` cannot tell."""
    total, todo, seen = 0, [root], set()
    while todo:
        pid = todo.pop()
        if pid in seen:
            continue
        seen.add(pid)
        try:
            with open(f"/proc/{pid}/stat") as f:
                fields = f.read().rpartition(")")[2].split()
            total += int(fields[11]) + int(fields[12])         # utime, stime
            tids = os.listdir(f"/proc/{pid}/task")
        except (OSError, ValueError, IndexError):
            if pid == root:
                return None
            continue                     # a child that has just exited
        for tid in tids:                 # threads come and go (torch's, MuJoCo's): one that has just ended is skipped
            try:
                with open(f"/proc/{pid}/task/{tid}/children") as f:
                    todo.extend(int(c) for c in f.read().split())
            except (OSError, ValueError):
                continue
    return total / _TICK


class HostLoad:
    """The cores that processes other than this one and its children (a test worker) keep busy, over the last
    ``window`` seconds or more: the busy time of the CPUs this process may run on (its affinity: a scheduler's
    cpuset, not the other jobs' cores) less this process tree's, per second.

    :meth:`others` is cheap to call often: it reads ``/proc`` again only once ``window`` seconds have passed, and
    returns the last measurement in between (None before the first, and where ``/proc`` is not available).

    Examples:
        >>> load = HostLoad(window=0.0)
        >>> load.others() is None or load.others() >= 0.0
        True
    """

    def __init__(self, window: float = 1.0, pid: int | None = None) -> None:
        self.window, self.pid = float(window), os.getpid() if pid is None else pid
        try:
            self.cpus: set[int] | None = set(os.sched_getaffinity(0))
        except AttributeError:        # not on Linux
            self.cpus = None
        self._last = self._sample()
        self._others: float | None = None

    def _sample(self) -> tuple[float, float, float] | None:
        busy, own = _host_busy_seconds(self.cpus), _tree_cpu_seconds(self.pid)
        return None if busy is None or own is None else (time.perf_counter(), busy, own)

    def others(self) -> float | None:
        """Busy cores outside this process tree over the last window (None: unknown)."""
        if self._last is not None and time.perf_counter() - self._last[0] < self.window:
            return self._others
        now = self._sample()
        if now is not None and self._last is not None and now[0] > self._last[0]:
            self._others = max(0.0, (now[1] - self._last[1]) - (now[2] - self._last[2])) / (now[0] - self._last[0])
        self._last = now
        return self._others


class IdleCoreThreads:
    """Sets the learner's torch threads before each stage of a cycle.

    Where :func:`thread_count_invariant` holds (the thread count cannot change a result): at most ``threads``
    while ``tester.busy``, else at most ``cores`` (default: :func:`available_cores`), and never more than the
    cores left free, that is ``cores`` less the cores other processes keep busy (``load``) and less the test
    worker's while it runs, rounded to the nearest core, at least one. Elsewhere: ``threads``, always.

    Args:
        threads (int): the learner's threads while a test runs beside it (the config's ``threads``).
        tester: anything with a ``busy`` flag (:mod:`bbhgg.train.testing`'s testers).
        cores (int, optional): the threads while the tester idles. Defaults to the process's cores.
        load: anything whose ``others()`` gives the cores busy outside this process tree, or None where unknown
            (then only the first two rules apply). Defaults to a :class:`HostLoad`.
        dtype: the learner's precision (:attr:`bbhgg.train.learner.Learner.dtype`), for
            :func:`thread_count_invariant`. Defaults to float32.

    Examples:
        >>> from types import SimpleNamespace
        >>> tester = SimpleNamespace(busy=True)
        >>> plan = IdleCoreThreads(1, tester, cores=1)
        >>> plan.apply(), torch.get_num_threads()
        (1, 1)
    """

    def __init__(self, threads: int, tester, cores: int | None = None, load=None,
                 dtype: torch.dtype = torch.float32) -> None:
        self.threads, self.tester = int(threads), tester
        self.cores = available_cores() if cores is None else int(cores)
        top = max(self.threads, self.cores)
        self.adaptive = thread_count_invariant(top, dtype)
        self.idle = top if self.adaptive else self.threads
        self.load = (HostLoad() if self.adaptive and top > 1 else None) if load is None else load

    def apply(self) -> int:
        """Set and return the thread count for the stage that starts now."""
        busy = self.tester.busy
        n = self.threads if busy else self.idle
        if self.adaptive and n > 1 and self.load is not None:
            others = self.load.others()
            if others is not None:
                n = max(1, min(n, int(self.cores - others - (1 if busy else 0) + 0.5)))
        if torch.get_num_threads() != n:
            torch.set_num_threads(n)
        return n
