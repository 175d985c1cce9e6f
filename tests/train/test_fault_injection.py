"""Tiny FetchPush runs attacked as a hostile user would (issue 50, "How it is checked"): what the unit tests of
test_checkpoint_safety.py, test_run_folder.py, test_fault_tolerance.py, test_config_checkpoint.py and
test_evaluate.py do not already cover, end to end through ``recipes/train.py`` and ``recipes/evaluate.py``:

- ``fork_from`` sources with planted code-running pickles and damaged files (point 1, 2);
- a ``latest`` pointer naming a folder outside the run, as a symbolic link and as ``../x`` (point 2);
- damaged replay folders of a real run: the resume falls back and still logs what an uninterrupted run logs
  (points 2, 5);
- kills in the middle of a checkpoint's write (inside its temporary folder, and between its rename and the pointer)
  (points 2, 5);
- two trainers started on one folder at the same instant (point 3);
- a full disk: a real, small tmpfs file system (skipped where it cannot be mounted) (point 7);
- a run configured for CUDA evaluated on a CPU-only machine, and ``device=cuda`` without CUDA (point 7);
- ``evaluate.py`` on damaged, planted and missing checkpoints, ``train.py`` on wrong config types and ranges from
  the command line (point 8).
"""
from __future__ import annotations

import hashlib
import json
import os
import pickle
import shutil
import signal
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest
import torch

pytestmark = pytest.mark.slow   # recipes in subprocesses: not in the fast lane (pytest -m "not slow")

ROOT = Path(__file__).resolve().parents[2]
TINY = ["experiment=small", "task=FetchPush", "episodes=4", "updates_per_episode=2", "warmup_steps=100",
        "eval_episodes=4", "batch_size=32", "buffer_episodes=40", "hidden=32", "threads=1", "method=hgg"]
ENV = {**os.environ, "MUJOCO_GL": "egl", "PYTHONUNBUFFERED": "1", "PYTHONPATH": str(ROOT)}
CYCLES = 6                      # experiment=small: task.epochs=1 is 6 cycles


def train(run_dir, *overrides, timeout=600, prefix=()) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, *prefix, str(ROOT / "recipes" / "train.py"), *TINY, f"run_dir={run_dir}",
                           *overrides], capture_output=True, text=True, env=ENV, timeout=timeout)


def ok(p: subprocess.CompletedProcess) -> subprocess.CompletedProcess:
    assert p.returncode == 0, p.stdout[-3000:] + p.stderr[-3000:]
    return p


def error_lines(p: subprocess.CompletedProcess) -> list[str]:
    """stderr without the warnings module's lines (a warning is two lines: the message and its source line)."""
    lines = [ln for ln in p.stderr.strip().splitlines() if ln.strip()]
    out, skip = [], False
    for ln in lines:
        if "Warning: " in ln and ".py:" in ln:
            skip = True                     # the warning's line, then the source line it quotes
            continue
        if skip and ln.startswith("  "):
            skip = False
            continue
        skip = False
        out.append(ln)
    return out


def logs(run_dir) -> dict[str, list[str]]:
    """Every CSV log file row by row; the time/* files (seconds differ between runs) by their steps only."""
    root = Path(run_dir) / "log" / "scalars"
    out = {}
    for p in sorted(root.rglob("*.csv")):
        rel = p.relative_to(root).as_posix()
        rows = p.read_text().splitlines()
        out[rel] = [r.split(",")[0] for r in rows] if rel.startswith("time/") else rows
    return out


def tree_hash(path: Path) -> dict:
    return {p.relative_to(path).as_posix(): ("dir",) if p.is_dir() and not p.is_symlink()
            else hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted(path.rglob("*"))}


def pointer(run_dir) -> str:
    return (Path(run_dir) / "latest").read_text().strip()


class Payload:
    """A pickle whose loading runs a shell command that creates ``marker``."""

    def __init__(self, marker: Path) -> None:
        self.marker = marker

    def __reduce__(self):
        return (os.system, (f"touch {self.marker}",))


def plant(path: Path, marker: Path) -> None:
    if path.exists():
        os.chmod(path, 0o644)               # replay chunks are read-only
        path.unlink()
    path.write_bytes(pickle.dumps(Payload(marker)))


def flip(path: Path) -> None:
    data = bytearray(path.read_bytes())
    os.chmod(path, 0o644)
    mid = len(data) // 2
    data[mid:mid + 16] = bytes(b ^ 0xFF for b in data[mid:mid + 16])
    path.unlink()                           # a new inode: the hard-linked older checkpoints keep theirs
    path.write_bytes(bytes(data))


def copy_run(src: Path, dst: Path) -> Path:
    shutil.copytree(src, dst, symlinks=True)
    (dst / ".lock").unlink(missing_ok=True)
    return dst


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """Two uninterrupted references: ``one`` (task.epochs=1, 6 cycles) and ``two`` (task.epochs=2, 12 cycles)."""
    root = tmp_path_factory.mktemp("reference")
    ok(train(root / "one"))
    ok(train(root / "two", "task.epochs=2"))
    assert pointer(root / "one") == "latest-000006" and pointer(root / "two") == "latest-000012"
    return {"one": root / "one", "two": root / "two"}


# --- point 1, 2: fork_from sources with planted pickles and damaged files ---------------------------------------
def test_fork_from_refuses_planted_pickles_and_skips_damaged_checkpoints(runs, tmp_path):
    marker = tmp_path / "pwned"
    src = copy_run(runs["one"], tmp_path / "src")
    plant(src / "latest-000006" / "replay" / "prefetch.pkl", marker)           # an extra file, TorchRL's name
    plant(src / "latest-000005" / "replay" / "replay.json", marker)            # a listed file replaced
    before = tree_hash(src)
    p = train(tmp_path / "fork1", f"fork_from={src}")
    errors = error_lines(p)
    assert p.returncode != 0 and len(errors) >= 1, p.stderr[-3000:]
    assert errors[0].startswith(f"cannot fork {src}: no intact 'latest' checkpoint"), errors
    text = p.stderr
    assert "latest-000006/replay/prefetch.pkl: a pickle file, refused" in text
    assert "latest-000005/replay/replay.json: " in text
    assert not marker.exists() and tree_hash(src) == before                    # nothing ran, the source unchanged
    assert not list((tmp_path / "fork1").glob("latest*"))

    p = train(tmp_path / "fork2", f"fork_from={src / 'latest-000006'}")         # one folder: no fallback
    errors = error_lines(p)
    assert p.returncode != 0 and len(errors) == 1 and "latest-000006/replay/prefetch.pkl: a pickle file, refused" \
        in errors[0], p.stderr[-3000:]
    assert not marker.exists()

    # a damaged newest checkpoint: the fork starts from the intact older one and says which file failed
    src2 = copy_run(runs["one"], tmp_path / "src2")
    flip(src2 / "latest-000006" / "state.safetensors")
    p = ok(train(tmp_path / "fork3", f"fork_from={src2}", "task.epochs=2"))
    assert "latest-000006/state.safetensors: SHA-256 differs" in p.stderr
    assert f"forked from {src2 / 'latest-000005'} at cycle 5" in p.stdout
    assert pointer(tmp_path / "fork3") == "latest-000012" and not marker.exists()


# --- point 2: a pointer never leaves the run folder ---------------------------------------------------------------
@pytest.mark.parametrize("kind", ["symlink", "dotdot"])
def test_a_latest_pointer_outside_the_run_is_never_followed(runs, tmp_path, kind):
    marker = tmp_path / "pwned"
    run = copy_run(runs["one"], tmp_path / "run")
    evil = tmp_path / "evil"                                        # an intact-looking checkpoint outside the run
    evil.mkdir()
    shutil.copytree(run / "latest-000006", evil / "latest-000099")
    plant(evil / "latest-000099" / "state.safetensors", marker)
    (evil / "latest").write_text("latest-000099\n")
    outside = tree_hash(evil)
    (run / "latest").unlink()
    if kind == "symlink":
        (run / "latest").symlink_to(evil / "latest")
    else:
        (run / "latest").write_text("../evil/latest-000099\n")
    p = ok(train(run, "task.epochs=2"))
    assert "the pointer latest" in p.stderr and "refused" in p.stderr, p.stderr[-2000:]
    assert f"resumed from {run / 'latest-000006'} at cycle 6" in p.stdout
    assert not marker.exists() and tree_hash(evil) == outside
    assert not (run / "latest").is_symlink() and pointer(run) == "latest-000012"
    assert logs(run) == logs(runs["two"])


# --- points 2, 5: damaged replay folders of a real run ----------------------------------------------------------
@pytest.mark.parametrize("damage", ["replay folder deleted", "chunk replaced by a pickle"])
def test_a_damaged_replay_falls_back_and_the_logs_match(runs, tmp_path, damage):
    marker = tmp_path / "pwned"
    run = copy_run(runs["one"], tmp_path / "run")
    replay = run / "latest-000006" / "replay"
    if damage == "replay folder deleted":
        shutil.rmtree(replay)
        named = "latest-000006/replay/"
    else:
        chunk = sorted(replay.glob("chunk-*"))[-1]
        plant(chunk, marker)
        named = f"latest-000006/replay/{chunk.name}"
    p = ok(train(run, "task.epochs=2"))
    assert named in p.stderr and "falling back" in p.stderr, p.stderr[-2000:]
    assert f"resumed from {run / 'latest-000005'} at cycle 5" in p.stdout
    assert not marker.exists()
    assert logs(run) == logs(runs["two"])                  # cycle 6 redone, logged once, as the reference logs it


# --- points 2, 5: kills in the middle of a checkpoint's write ---------------------------------------------------
KILL_IN_WRITE = textwrap.dedent('''
    import os, runpy, signal, sys
    from pathlib import Path
    import bbhgg.train.checkpoint as ck
    point, at = os.environ["KILL_POINT"], f"{int(os.environ['KILL_AT']):06d}"
    write = ck.write_bytes_synced
    def write_bytes_synced(path, data):
        path = Path(path)
        if point == "manifest" and path.name == "manifest.json" and path.parent.name == f".tmp-latest-{at}":
            os.kill(os.getpid(), signal.SIGKILL)         # every file of the checkpoint written, not its manifest
        if point == "pointer" and path.name == ".latest.tmp" and (path.parent / f"latest-{at}").is_dir():
            os.kill(os.getpid(), signal.SIGKILL)         # the folder renamed, the pointer not yet moved
        return write(path, data)
    ck.write_bytes_synced = write_bytes_synced
    sys.argv = sys.argv[1:]
    runpy.run_path(sys.argv[0], run_name="__main__")
''')


@pytest.mark.parametrize("point", ["manifest", "pointer"])
def test_a_kill_during_a_checkpoint_write_resumes_and_logs_once(runs, tmp_path, point):
    killer = tmp_path / "killer.py"
    killer.write_text(KILL_IN_WRITE)
    run = tmp_path / "run"
    p = subprocess.run([sys.executable, str(killer), str(ROOT / "recipes" / "train.py"), *TINY, f"run_dir={run}"],
                       capture_output=True, text=True, env={**ENV, "KILL_POINT": point, "KILL_AT": "3"}, timeout=600)
    assert p.returncode == -signal.SIGKILL, p.stdout[-2000:] + p.stderr[-2000:]
    assert pointer(run) == "latest-000002"
    assert (run / ".tmp-latest-000003").is_dir() if point == "manifest" else (run / "latest-000003").is_dir()
    p = ok(train(run))
    assert f"resumed from {run / 'latest-000002'} at cycle 2" in p.stdout
    assert not list(run.glob(".tmp-*")) and pointer(run) == "latest-000006"
    assert logs(run) == logs(runs["one"])


# --- point 3: two trainers started at the same instant -----------------------------------------------------------
def test_two_trainers_started_at_once_one_runs_the_other_is_refused(runs, tmp_path):
    run = tmp_path / "run"
    cmd = [sys.executable, str(ROOT / "recipes" / "train.py"), *TINY, f"run_dir={run}"]
    procs = [subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=ENV)
             for _ in range(2)]
    outs = [pr.communicate(timeout=600) for pr in procs]
    codes = [pr.returncode for pr in procs]
    assert sorted(c == 0 for c in codes) == [False, True], (codes, [o[1][-2000:] for o in outs])
    winner, loser = (0, 1) if codes[0] == 0 else (1, 0)
    lines = (outs[loser][0] + outs[loser][1]).strip().splitlines()
    assert len(lines) == 1 and f"is in use by PID {procs[winner].pid}" in lines[0], lines
    assert logs(run) == logs(runs["one"])                       # no row doubled
    assert json.loads((run / "starts.jsonl").read_text().splitlines()[0])      # one start recorded
    assert len((run / "starts.jsonl").read_text().splitlines()) == 1


# --- point 7: a full disk (a real 8 MiB tmpfs) --------------------------------------------------------------------
@pytest.fixture
def small_disk(tmp_path):
    disk = tmp_path / "disk"
    disk.mkdir()
    if os.geteuid() != 0 or shutil.which("mount") is None:
        pytest.skip("mounting a small tmpfs needs root")
    p = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=8m", "tmpfs", str(disk)], capture_output=True, text=True)
    if p.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here: {p.stderr.strip()}")
    yield disk
    subprocess.run(["umount", "-l", str(disk)], check=False)


def _fill(disk: Path, leave: int) -> Path:
    """Fill ``disk`` up to ``leave`` bytes free, with one file."""
    filler = disk / "filler"
    with open(filler, "wb") as f:
        try:
            while True:
                f.write(b"\0" * (1 << 16))
                f.flush()
        except OSError:
            pass
    st = os.statvfs(disk)
    assert st.f_bavail * st.f_frsize < (1 << 16)
    os.truncate(filler, max(0, filler.stat().st_size - leave))
    return filler


def test_a_full_disk_is_one_line_keeps_latest_and_the_run_resumes(runs, small_disk):
    run = small_disk / "run"
    ok(train(run))
    latest_before = tree_hash(run / "latest-000006")
    filler = _fill(small_disk, leave=48 * 1024)           # room for logs, not for a checkpoint
    for attempt in range(2):                              # the SIGBUS came back on every retry
        p = train(run, "task.epochs=2")
        errors = error_lines(p)
        assert p.returncode not in (0, -signal.SIGBUS, -signal.SIGSEGV), p.returncode
        assert p.returncode > 0 and len(errors) == 1, (p.returncode, p.stderr[-3000:])
        assert "No space left on device [errno 28 ENOSPC]" in errors[0] and "latest-0000" in errors[0], errors
        assert pointer(run) == "latest-000006" and tree_hash(run / "latest-000006") == latest_before
        assert not list(run.glob(".tmp-*"))
    filler.unlink()                                       # space is back
    p = ok(train(run, "task.epochs=2"))
    assert f"resumed from {run / 'latest-000006'} at cycle 6" in p.stdout
    assert pointer(run) == "latest-000012"
    assert logs(run) == logs(runs["two"])


# --- point 7: CUDA runs on a CPU-only machine ----------------------------------------------------------------------
def test_a_run_configured_for_cuda_evaluates_on_the_cpu(runs, tmp_path):
    """A checkpoint's files carry no device (safetensors); a run trained with device=cuda (its config.json says
    so) is evaluated on a machine without CUDA, and resuming it there with device=cuda is one clear line."""
    run = copy_run(runs["one"], tmp_path / "run")
    cfg = json.loads((run / "config.json").read_text())
    cfg["device"] = "cuda"
    (run / "config.json").write_text(json.dumps(cfg))
    p = subprocess.run([sys.executable, str(ROOT / "recipes" / "evaluate.py"), f"run_dir={run}", "tag=latest",
                        "episodes=2"], capture_output=True, text=True, env=ENV, timeout=300)
    assert p.returncode == 0 and "latest-000006, cycle 6" in p.stdout, p.stdout[-2000:] + p.stderr[-2000:]
    assert json.loads((run / "eval-latest.json").read_text())["checkpoint"] == "latest-000006"
    if not torch.cuda.is_available():
        before = tree_hash(run)
        p = train(run, "device=cuda", "task.epochs=2")
        lines = (p.stdout + p.stderr).strip().splitlines()
        assert p.returncode == 2 and len(lines) == 1 and "torch sees no CUDA device" in lines[0], lines
        assert tree_hash(run) == before


# --- point 8: evaluate.py on damaged, planted and missing checkpoints --------------------------------------------
def evaluate(run, *overrides):
    return subprocess.run([sys.executable, str(ROOT / "recipes" / "evaluate.py"), f"run_dir={run}", "episodes=2",
                           *overrides], capture_output=True, text=True, env=ENV, timeout=300)


def test_evaluate_on_damaged_planted_and_missing_checkpoints(runs, tmp_path):
    marker = tmp_path / "pwned"
    run = copy_run(runs["one"], tmp_path / "run")
    bests = sorted(run.glob("best-0*"))
    assert bests
    flip(bests[-1] / "state.safetensors")
    if len(bests) > 1:                                    # the newest best damaged: the older one, with a warning
        p = evaluate(run, "tag=best")
        assert p.returncode == 0 and f"{bests[-1].name}/state.safetensors: SHA-256 differs" in p.stderr, \
            p.stdout[-2000:] + p.stderr[-2000:]
        assert json.loads((run / "eval-best.json").read_text())["checkpoint"] == bests[-2].name
    for b in bests[:-1]:
        plant(b / "state.json", marker)
    plant(run / "latest-000006" / "replay" / "prefetch.pkl", marker)
    before = tree_hash(run)
    p = evaluate(run, "tag=best")
    errors = error_lines(p)
    assert p.returncode != 0 and len(errors) == 1, p.stderr[-3000:]
    assert errors[0].startswith(f"cannot evaluate {run}: no intact 'best'"), errors
    assert f"{bests[-1].name}/state.safetensors" in errors[0] and not marker.exists()
    p = evaluate(run, "tag=latest-000006")                # one folder named: no fallback
    errors = error_lines(p)
    assert p.returncode != 0 and errors == [f"cannot evaluate {run}: latest-000006/replay/prefetch.pkl: a pickle "
                                            f"file, refused (never unpickled)"], p.stderr[-3000:]
    for tag in ("latest-000099", "reached"):
        p = evaluate(run, f"tag={tag}")
        errors = error_lines(p)
        assert p.returncode != 0 and len(errors) == 1 and "checkpoint" in errors[0] and tag in errors[0], errors
    assert not marker.exists() and tree_hash(run) == before          # evaluate.py wrote nothing on a refusal


# --- point 8: wrong config types and ranges from the command line ------------------------------------------------
@pytest.mark.parametrize("override, message", [
    ("episodes=abc", "episodes must be an int, got 'abc' (str)"),
    ("explore_eps=5", "explore_eps must be in [0, 1], got 5.0"),
    ("run_dir=''", "run_dir must not be empty or blank"),
])
def test_train_answers_a_bad_config_with_one_line_and_writes_nothing(tmp_path, override, message):
    run = tmp_path / "run"
    cwd = tmp_path / "cwd"
    cwd.mkdir()
    key = override.split("=")[0]
    args = [a for a in [*TINY, f"run_dir={run}"] if not a.startswith(key + "=")]
    p = subprocess.run([sys.executable, str(ROOT / "recipes" / "train.py"), *args, override],
                       capture_output=True, text=True, env=ENV, timeout=300, cwd=cwd)
    lines = (p.stdout + p.stderr).strip().splitlines()
    assert p.returncode == 2 and len(lines) == 1 and message in lines[0], (p.returncode, lines)
    assert not run.exists() and list(cwd.iterdir()) == []
