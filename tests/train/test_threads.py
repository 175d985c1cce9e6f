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
