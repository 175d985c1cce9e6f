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
    monkeypatch.setattr(threads_mod, "thread_count_invariant", lambda n, dtype=None: True)
    tester = Tester()
    plan = IdleCoreThreads(1, tester, cores=2)
    assert plan.apply() == 2 and torch.get_num_threads() == 2
    tester.busy = True
    assert plan.apply() == 1 and torch.get_num_threads() == 1


def test_threads_stay_fixed_where_the_kernels_depend_on_the_thread_count(monkeypatch):
    monkeypatch.setattr(threads_mod, "thread_count_invariant", lambda n, dtype=None: False)
    assert IdleCoreThreads(1, Tester(), cores=2).apply() == 1


def test_more_configured_threads_than_cores_are_kept_while_the_load_is_unknown(monkeypatch):
    monkeypatch.setattr(threads_mod, "thread_count_invariant", lambda n, dtype=None: True)
    assert IdleCoreThreads(3, Tester(), cores=2, load=Load(None)).apply() == 3


def test_the_invariance_check_restores_the_thread_count():
    before = torch.get_num_threads()
    thread_count_invariant.cache_clear()
    assert isinstance(thread_count_invariant(max(2, available_cores())), bool)
    assert isinstance(thread_count_invariant(max(2, available_cores()), torch.bfloat16), bool)  # a bf16 learner's
    assert torch.get_num_threads() == before and thread_count_invariant(1)
    assert not torch.is_autocast_enabled("cpu")                  # the bf16 check's autocast ends with it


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
    monkeypatch.setattr(threads_mod, "thread_count_invariant", lambda n, dtype=None: True)
    load = Load(others)
    plan = IdleCoreThreads(1, Tester(), cores=2, load=load)
    assert plan.apply() == expected and torch.get_num_threads() == expected and load.calls == 1


@pytest.mark.parametrize("threads, cores, busy, others, expected", [
    (1, 2, True, 5.0, 1),      # one thread needs no reading of the load
    (2, 2, True, 0.0, 1),      # beside the running test worker on 2 cores: 1 (2 would share a core with it)
    (2, 2, True, None, 2),     # no reading yet: the configured threads
    (2, 4, True, 0.0, 2),
    (2, 4, True, 2.0, 1),
    (2, 2, False, 1.0, 1),     # the config's default of 2 on a host two other runs keep busy: 1
    (2, 2, False, 0.1, 2),
    (1, 4, False, 1.2, 3),
])
def test_threads_are_the_free_cores_within_the_configured_bounds(monkeypatch, threads, cores, busy, others, expected):
    monkeypatch.setattr(threads_mod, "thread_count_invariant", lambda n, dtype=None: True)
    tester, load = Tester(), Load(others)
    tester.busy = busy
    assert IdleCoreThreads(threads, tester, cores=cores, load=load).apply() == expected
    assert load.calls == (0 if (threads if busy else max(threads, cores)) == 1 else 1)


def test_without_thread_count_invariance_the_configured_threads_stay_whatever_the_load(monkeypatch):
    monkeypatch.setattr(threads_mod, "thread_count_invariant", lambda n, dtype=None: False)
    tester, load = Tester(), Load(5.0)
    plan = IdleCoreThreads(2, tester, cores=4, load=load)
    assert plan.apply() == 2 and load.calls == 0
    assert IdleCoreThreads(2, tester, cores=4).load is None      # nothing to measure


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


@pytest.mark.skipif(not threads_mod._host_busy_seconds(), reason="needs Linux /proc")
def test_the_process_trees_cpu_is_read_while_threads_come_and_go():
    """torch's and MuJoCo's threads start and end while /proc is read: an ended thread is skipped, not a failed
    reading (the first version gave None in 16 % of 2000 calls under this churn)."""
    import os
    import threading
    import time
    stop = threading.Event()

    def churn():
        while not stop.is_set():
            t = threading.Thread(target=time.sleep, args=(0.0005,))
            t.start()
            t.join(0)

    workers = [threading.Thread(target=churn) for _ in range(3)]
    for w in workers:
        w.start()
    try:
        readings = [threads_mod._tree_cpu_seconds(os.getpid()) for _ in range(1000)]
    finally:
        stop.set()
        for w in workers:
            w.join()
    assert all(r is not None for r in readings)
