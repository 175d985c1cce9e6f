"""bbhgg.train.threads: the learner takes the cores an idle test worker leaves, only where results do not change."""
import pytest
import torch

from bbhgg.train import threads as threads_mod
from bbhgg.train.threads import IdleCoreThreads, available_cores, thread_count_invariant


class Tester:
    busy = False


@pytest.fixture(autouse=True)
def keep_threads():
    before = torch.get_num_threads()
    yield
    torch.set_num_threads(before)


def test_threads_follow_the_test_worker(monkeypatch):
    monkeypatch.setattr(threads_mod, "thread_count_invariant", lambda n: True)
    tester = Tester()
    plan = IdleCoreThreads(1, tester, cores=2)
    assert plan.apply() == 2 and torch.get_num_threads() == 2
    tester.busy = True
    assert plan.apply() == 1 and torch.get_num_threads() == 1


def test_threads_stay_fixed_where_the_kernels_depend_on_the_thread_count(monkeypatch):
    monkeypatch.setattr(threads_mod, "thread_count_invariant", lambda n: False)
    assert IdleCoreThreads(1, Tester(), cores=2).apply() == 1


def test_never_fewer_than_the_configured_threads(monkeypatch):
    monkeypatch.setattr(threads_mod, "thread_count_invariant", lambda n: True)
    assert IdleCoreThreads(3, Tester(), cores=2).apply() == 3


def test_the_invariance_check_restores_the_thread_count():
    before = torch.get_num_threads()
    thread_count_invariant.cache_clear()
    assert isinstance(thread_count_invariant(max(2, available_cores())), bool)
    assert torch.get_num_threads() == before and thread_count_invariant(1)


def test_the_thread_budget_of_a_scheduler_caps_the_cores(monkeypatch):
    monkeypatch.setenv("OMP_NUM_THREADS", "1")
    assert available_cores() == 1
    monkeypatch.setenv("OMP_NUM_THREADS", "64")
    assert 1 <= available_cores() <= 64
    monkeypatch.delenv("OMP_NUM_THREADS")
    assert available_cores() >= 1


class Load:
    def __init__(self, others):
        self.value, self.calls = others, 0

    def others(self):
        self.calls += 1
        return self.value


@pytest.mark.parametrize("others, expected", [(None, 2), (0.0, 2), (0.4, 2), (0.6, 1), (1.0, 1), (3.0, 1)])
def test_the_cores_other_processes_keep_busy_are_not_taken(monkeypatch, others, expected):
    """Torch threads sharing a core with another process wait for it at every parallel region (1.2-1.6 s per DDPG
    update on two threads beside two other runs, against 50 ms on one): the idle core is taken only if it is idle."""
    monkeypatch.setattr(threads_mod, "thread_count_invariant", lambda n: True)
    load = Load(others)
    plan = IdleCoreThreads(1, Tester(), cores=2, load=load)
    assert plan.apply() == expected and torch.get_num_threads() == expected and load.calls == 1


def test_a_busy_tester_needs_no_load_reading_and_the_configured_threads_stay(monkeypatch):
    monkeypatch.setattr(threads_mod, "thread_count_invariant", lambda n: True)
    tester, load = Tester(), Load(5.0)
    tester.busy = True
    assert IdleCoreThreads(1, tester, cores=2, load=load).apply() == 1 and load.calls == 0
    tester.busy = False
    assert IdleCoreThreads(2, tester, cores=4, load=load).apply() == 2      # never fewer than `threads`
    assert IdleCoreThreads(1, tester, cores=4, load=Load(1.2)).apply() == 3


def _spinner(cpu_seconds: float):
    """A child process that burns ``cpu_seconds`` of CPU, says so on stdout, then sleeps (alive) until killed."""
    import subprocess
    import sys
    code = ("import time\nt = time.process_time()\nwhile time.process_time() - t < %r: pass\nprint('spun', flush=True)\n"
            "time.sleep(60)\n" % cpu_seconds)
    return subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)


@pytest.mark.skipif(not threads_mod._host_busy_seconds(), reason="needs Linux /proc")
def test_host_load_counts_this_process_trees_cpu_as_its_own_and_the_rest_as_others():
    import os
    import time

    from bbhgg.train.threads import HostLoad, _tree_cpu_seconds

    # a busy child is part of this process's tree: its CPU time is counted as the tree's
    before = _tree_cpu_seconds(os.getpid())
    child = _spinner(0.5)
    try:
        assert child.stdout.readline().strip() == "spun"
        assert _tree_cpu_seconds(os.getpid()) - before >= 0.45
    finally:
        child.kill()
        child.wait()
    # measured for another process's tree (a sleeping one), the same busy child is "others"
    sleeper = _spinner(0.0)
    try:
        assert sleeper.stdout.readline().strip() == "spun"
        load = HostLoad(window=0.0, pid=sleeper.pid)
        t0 = time.perf_counter()
        child = _spinner(0.5)
        assert child.stdout.readline().strip() == "spun"
        others = load.others()
        assert others is not None and others * (time.perf_counter() - t0) >= 0.4
        child.kill()
        child.wait()
    finally:
        sleeper.kill()
        sleeper.wait()
    assert HostLoad(window=3600.0).others() is None          # no measurement before a window has passed


@pytest.mark.skipif(not threads_mod._host_busy_seconds(), reason="needs Linux /proc")
def test_host_load_reads_only_the_cpus_this_process_may_run_on():
    """Under a scheduler's cpuset the other jobs' cores are not this job's load: the per-CPU lines of /proc/stat
    of the affinity set are summed, and over every CPU they make the host's total."""
    import os
    cpus = set(os.sched_getaffinity(0))
    with open("/proc/stat") as f:
        n = sum(1 for line in f if line.startswith("cpu") and line[3].isdigit())
    every, mine = threads_mod._host_busy_seconds(set(range(n))), threads_mod._host_busy_seconds(cpus)
    total = threads_mod._host_busy_seconds()
    assert abs(every - total) <= 0.05 * total + 1.0          # read moments apart
    assert mine <= every + 1.0 and threads_mod._host_busy_seconds(set()) == 0.0
