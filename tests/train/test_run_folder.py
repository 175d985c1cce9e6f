"""One trainer per run folder (an flock released on any exit), no run started over by mistake, logs rewound to
their checkpoint (issue 50, points 3-5)."""
from __future__ import annotations

import hashlib
import json
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from bbhgg.train.run_folder import RunFolder, RunFolderError

ROOT = Path(__file__).resolve().parents[2]
TINY = ["experiment=small", "task=FetchPush", "episodes=4", "updates_per_episode=2", "warmup_steps=100",
        "eval_episodes=4", "batch_size=32", "buffer_episodes=40", "hidden=32", "threads=1", "method=hgg", "cycles=2"]
ENV = {**os.environ, "MUJOCO_GL": "egl", "PYTHONUNBUFFERED": "1", "PYTHONPATH": str(ROOT)}


def folder_hash(path: Path) -> dict:
    """Every entry of a folder tree: its kind and, for a file, its content's SHA-256 and its mtime."""
    out = {}
    for p in sorted(path.rglob("*")):
        rel = p.relative_to(path).as_posix()
        out[rel] = ("dir",) if p.is_dir() else (hashlib.sha256(p.read_bytes()).hexdigest(), p.stat().st_mtime_ns)
    return out


def train(run_dir, *overrides, check=True, timeout=300):
    p = subprocess.run([sys.executable, str(ROOT / "recipes" / "train.py"), *TINY, f"run_dir={run_dir}", *overrides],
                       capture_output=True, text=True, env=ENV, timeout=timeout)
    if check and p.returncode != 0:
        raise AssertionError(p.stdout[-3000:] + p.stderr[-3000:])
    return p


HOLD = textwrap.dedent("""
    import sys, time
    from bbhgg.train.run_folder import RunFolder
    RunFolder(sys.argv[1]).lock()
    print("locked", flush=True)
    time.sleep(600)
""")


def hold_lock(path: Path) -> subprocess.Popen:
    proc = subprocess.Popen([sys.executable, "-c", HOLD, str(path)], stdout=subprocess.PIPE, text=True, env=ENV)
    assert proc.stdout.readline().strip() == "locked"
    return proc


HOLD_WITH_CHILDREN = textwrap.dedent("""
    import multiprocessing as mp, sys, time
    from concurrent.futures import ProcessPoolExecutor
    from bbhgg.train.run_folder import RunFolder
    RunFolder(sys.argv[1]).lock()
    kids = [mp.get_context(m).Process(target=time.sleep, args=(600,), daemon=False) for m in ("fork", "spawn")]
    for k in kids:
        k.start()
    pool = ProcessPoolExecutor(1, mp_context=mp.get_context("spawn"))
    pool.submit(time.sleep, 600)
    time.sleep(1.0)
    print(" ".join(str(pid) for pid in [k.pid for k in kids] + list(pool._processes)), flush=True)
    time.sleep(600)
""")


class TestLock:
    def test_a_second_holder_is_refused_with_the_holders_pid_and_nothing_changes(self, tmp_path):
        run = tmp_path / "run"
        holder = hold_lock(run)
        try:
            (run / "x.txt").write_text("kept")
            before = folder_hash(run)
            with pytest.raises(RunFolderError) as e:
                RunFolder(run).lock()
            msg = str(e.value)
            assert "\n" not in msg and f"in use by PID {holder.pid} on " in msg and " since 20" in msg
            assert folder_hash(run) == before
            record = json.loads((run / ".lock").read_text())
            assert record["pid"] == holder.pid and record["host"] and record["started"]
        finally:
            holder.kill()
            holder.wait()
        RunFolder(run).lock().release()                 # the kernel dropped the killed holder's lock

    def test_kill_9_releases_the_lock_though_its_children_live_on(self, tmp_path):
        """A holder with a forked child, a spawned child and a spawn process pool is killed -9; its children live
        on, and a new process gets the lock at once (no child holds the descriptor)."""
        run = tmp_path / "run"
        proc = subprocess.Popen([sys.executable, "-c", HOLD_WITH_CHILDREN, str(run)], stdout=subprocess.PIPE,
                                text=True, env=ENV)
        kids = [int(p) for p in proc.stdout.readline().split()]   # the forked and the spawned child, the pool's worker
        assert len(kids) == 3
        try:
            with pytest.raises(RunFolderError):
                RunFolder(run).lock()
            proc.send_signal(signal.SIGKILL)
            proc.wait()
            for pid in kids:
                os.kill(pid, 0)                         # still alive (raises if not)
            RunFolder(run).lock().release()
        finally:
            for pid in kids:
                try:
                    os.kill(pid, signal.SIGKILL)
                except ProcessLookupError:
                    pass

    def test_the_lock_descriptor_is_close_on_exec(self, tmp_path):
        import fcntl

        folder = RunFolder(tmp_path / "run").lock()
        try:
            assert fcntl.fcntl(folder._fd, fcntl.F_GETFD) & fcntl.FD_CLOEXEC
        finally:
            folder.release()


class TestPrepare:
    def _run(self, path: Path) -> Path:
        (path / "latest-000003").mkdir(parents=True)
        (path / "latest").write_text("latest-000003\n")
        (path / "log" / "scalars").mkdir(parents=True)
        (path / "log" / "scalars" / "a.csv").write_text("1,0.5\n")
        return path

    def test_resume_false_over_a_run_is_refused_and_the_folder_left_as_it_was(self, tmp_path):
        run = self._run(tmp_path / "run")
        before = folder_hash(run)
        folder = RunFolder(run).lock()
        with pytest.raises(RunFolderError, match="holds a run .* overwrite=true moves it aside"):
            folder.prepare(resume=False, overwrite=False)
        assert not folder.locked and folder_hash(run) == before and not (run / ".lock").exists()

    def test_overwrite_moves_the_old_run_aside(self, tmp_path):
        run = self._run(tmp_path / "run")
        before = folder_hash(run)
        folder = RunFolder(run).lock()
        assert folder.prepare(resume=False, overwrite=True) is False
        aside = [p for p in tmp_path.iterdir() if p.name.startswith("run.old-")]
        assert len(aside) == 1 and folder_hash(aside[0]) == before   # everything, unchanged, in one place
        assert [p.name for p in run.iterdir()] == [".lock"] and folder.locked
        folder.release()

    def test_resume(self, tmp_path):
        run = self._run(tmp_path / "run")
        with RunFolder(run) as folder:
            assert folder.prepare(resume=True) is True
        with RunFolder(tmp_path / "empty") as folder:
            assert folder.prepare(resume=True) is False and folder.prepare(resume=False) is False


class TestLogs:
    def test_restore_cuts_back_and_removes_later_files(self, tmp_path):
        with RunFolder(tmp_path / "run") as folder:
            scalars = folder.log_dir / "scalars"
            (scalars / "train").mkdir(parents=True)
            (scalars / "train" / "a.csv").write_text("1,0.1\n2,0.2\n")
            (scalars / "b.csv").write_text("1,1.0\n")
            state = folder.log_state()
            assert state == {"scalars/b.csv": 6, "scalars/train/a.csv": 12}
            assert json.loads(json.dumps(state)) == state                 # plain JSON for the checkpoint codec
            with open(scalars / "train" / "a.csv", "a") as f:
                f.write("3,0.3\n2,0.25\n")                                # a cycle, an asynchronous test after it
            (scalars / "c.csv").write_text("3,7.0\n")                     # a file first written after it
            assert folder.restore_logs(state) == []
            assert (scalars / "train" / "a.csv").read_text() == "1,0.1\n2,0.2\n"
            assert not (scalars / "c.csv").exists() and (scalars / "b.csv").read_text() == "1,1.0\n"
            (scalars / "b.csv").write_text("")                            # rows lost outside: said, not hidden
            warnings = folder.restore_logs(state)
            assert len(warnings) == 1 and "b.csv is shorter than at the checkpoint" in warnings[0]
            assert folder.restore_logs({}) == [] and folder._log_files() == {}   # a fresh start: no logs
            assert "not rewound" in folder.restore_logs(None)[0]

    def test_a_full_disk_is_one_line_and_leaves_the_file_as_it_was(self, tmp_path, monkeypatch):
        import errno as _errno

        run = RunFolder(tmp_path / "run").lock()
        run.write_text("config.json", "old")

        def full(fd):
            raise OSError(_errno.ENOSPC, "No space left on device")

        monkeypatch.setattr(os, "fsync", full)
        with pytest.raises(RunFolderError, match=r"^cannot write .*config.json: No space left on device "
                                                 r"\[errno 28 ENOSPC\]$"):
            run.write_text("config.json", "new")
        monkeypatch.undo()
        assert (run.path / "config.json").read_text() == "old" and sorted(p.name for p in run.path.iterdir()) == \
            [".lock", "config.json"]
        run.release()

    def test_changing_the_folder_needs_the_lock(self, tmp_path):
        with pytest.raises(RuntimeError, match="lock"):
            RunFolder(tmp_path).restore_logs({})


# --- the recipe -------------------------------------------------------------------------------------------------
def test_train_refuses_a_locked_folder_and_a_restart_over_a_run(tmp_path):
    run = tmp_path / "run"
    train(run)
    before = folder_hash(run)
    holder = hold_lock(run)                             # another process holds the folder
    try:
        p = train(run, "task.epochs=2", check=False)
    finally:
        holder.kill()
        holder.wait()
    lines = (p.stdout + p.stderr).strip().splitlines()
    assert p.returncode != 0 and len(lines) == 1 and f"in use by PID {holder.pid}" in lines[0], lines
    before[".lock"] = ("the holder's record",)          # the test's holder wrote its own record there
    after = folder_hash(run)
    after[".lock"] = ("the holder's record",)
    assert after == before
    before = folder_hash(run)
    p = train(run, "resume=false", check=False)         # a fresh start over the run: refused, nothing changed
    lines = (p.stdout + p.stderr).strip().splitlines()
    assert p.returncode != 0 and len(lines) == 1 and "holds a run" in lines[0], lines
    assert folder_hash(run) == before
    p = train(run, "resume=false", "overwrite=true")    # moved aside, then a new run from cycle 0
    aside = [d for d in tmp_path.iterdir() if d.name.startswith("run.old-")]
    assert len(aside) == 1 and "is now in" in p.stdout
    assert {k: v for k, v in folder_hash(aside[0]).items() if k != ".lock"} == \
        {k: v for k, v in before.items() if k != ".lock"}
    assert sorted(c.name for c in run.glob("latest-*")) == ["latest-000001", "latest-000002"]
    assert len((run / "log" / "scalars" / "train" / "success.csv").read_text().splitlines()) == 2


def test_kill_9_with_worker_processes_then_a_new_start_gets_the_lock(tmp_path):
    """collector_workers=2 (TorchRL's MultiSyncCollector, spawned workers) and eval_async=true (a spawn process
    pool): the trainer is killed -9 after its first checkpoint; the folder can be locked at once, and the same
    command resumes and completes."""
    run = tmp_path / "run"
    cmd = [sys.executable, str(ROOT / "recipes" / "train.py"), *TINY, f"run_dir={run}", "collector_workers=2",
           "eval_async=true", "task.epochs=2"]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=ENV)
    deadline = time.time() + 240
    while time.time() < deadline and proc.poll() is None and not (run / "latest").exists():
        time.sleep(0.05)
    assert proc.poll() is None, proc.stdout.read()[-2000:]
    children = subprocess.run(["pgrep", "-P", str(proc.pid)], capture_output=True, text=True).stdout.split()
    assert len(children) >= 3, children                 # two collector workers and the tester (and mp's helpers)
    proc.send_signal(signal.SIGKILL)
    proc.communicate(timeout=60)
    RunFolder(run).lock().release()                     # no worker keeps the lock
    p = subprocess.run(cmd, capture_output=True, text=True, env=ENV, timeout=600)
    assert p.returncode == 0 and "resumed from" in p.stdout, p.stdout[-2000:] + p.stderr[-2000:]
    assert json.loads((run / "result.json").read_text())["cycle"] == 4
    for pid in children:                                # the killed trainer's orphans, if any are left
        try:
            os.kill(int(pid), signal.SIGKILL)
        except ProcessLookupError:
            pass
