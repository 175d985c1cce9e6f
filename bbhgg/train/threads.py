"""The learner's torch threads: the cores a worker's test leaves free (docs/design.md, "Speed").

With the per-cycle tests in a worker process (``eval_async``), the test takes one core for part of a cycle. While it
runs the learner keeps ``threads``; while it idles the learner takes every core of the process (the encoder's
convolutions and the updates' matrix products run about 1.5-1.8x faster on two cores than on one). That is done
only where the results do not depend on the thread count: :func:`thread_count_invariant` checks, once per process,
that the kernels the learner uses (linear layers forward and backward at the update's batch, the encoder's plain and
grouped convolutions) give bit-identical outputs on 1 and ``n`` threads on this CPU; else the thread count stays
fixed, so a run never depends on when its tests finish.
"""
from __future__ import annotations

import functools
import os

import torch

__all__ = ["IdleCoreThreads", "thread_count_invariant", "available_cores"]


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
def thread_count_invariant(threads: int) -> bool:
    """Do 1 and ``threads`` torch threads give bit-identical results for the learner's kernels on this CPU?

    Examples:
        >>> thread_count_invariant(1)
        True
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
        y = torch.nn.functional.linear(torch.relu(torch.nn.functional.linear(x, a)), b)
        y.square().mean().backward()
        with torch.no_grad():
            f = torch.relu(torch.nn.functional.conv2d(img, c1, stride=2))
            f = torch.nn.functional.conv2d(f, c2, stride=2, groups=5)
        return [y.detach(), a.grad, b.grad, f]

    before = torch.get_num_threads()
    try:
        torch.set_num_threads(1)
        one = run()
        torch.set_num_threads(threads)
        many = run()
    finally:
        torch.set_num_threads(before)
    return all(torch.equal(u, v) for u, v in zip(one, many))


class IdleCoreThreads:
    """Sets the learner's torch threads before each stage of a cycle: ``threads`` while ``tester.busy``, else
    ``cores`` (default: :func:`available_cores`) where :func:`thread_count_invariant` holds.

    Args:
        threads (int): the learner's threads while a test runs beside it (the config's ``threads``).
        tester: anything with a ``busy`` flag (:mod:`bbhgg.train.testing`'s testers).
        cores (int, optional): the threads while the tester idles. Defaults to the process's cores.

    Examples:
        >>> from types import SimpleNamespace
        >>> tester = SimpleNamespace(busy=True)
        >>> plan = IdleCoreThreads(1, tester, cores=1)
        >>> plan.apply(), torch.get_num_threads()
        (1, 1)
    """

    def __init__(self, threads: int, tester, cores: int | None = None) -> None:
        self.threads, self.tester = int(threads), tester
        cores = available_cores() if cores is None else int(cores)
        self.idle = max(self.threads, cores) if thread_count_invariant(max(self.threads, cores)) else self.threads

    def apply(self) -> int:
        """Set and return the thread count for the stage that starts now."""
        n = self.threads if self.tester.busy else self.idle
        if torch.get_num_threads() != n:
            torch.set_num_threads(n)
        return n
