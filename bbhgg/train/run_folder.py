"""A run folder owned by one trainer at a time, and logs that a resume rewinds to its checkpoint.

:class:`RunFolder` is what ``recipes/train.py`` does with ``<run_dir>`` before it writes anything there:

- :meth:`RunFolder.lock` takes an exclusive OS lock (``fcntl.flock``) on ``<run_dir>/.lock`` and writes the
  holder (PID, host, start time, command line) into it. The kernel drops the lock when the process ends, however
  it ends (``kill -9`` included). The descriptor is close-on-exec and is closed in forked children, so no worker
  process (the tester's spawn pool, TorchRL's collector workers) keeps the folder locked after its parent died. A
  second trainer on the same folder gets :class:`RunFolderError` with one line naming the holder, having changed
  nothing. Readers (``recipes/evaluate.py``) take no lock: checkpoints are complete folders behind a pointer that
  is replaced atomically, so reading one while a trainer runs is safe and does not disturb it.
- :meth:`RunFolder.prepare` decides between resuming and a fresh start: ``resume=false`` into a folder that holds
  a run (a checkpoint, a pointer, logs, a result) is refused unless ``overwrite=true``, which first moves the old
  run's files aside into the sibling ``<run_dir>.old-<UTC time>/`` (never deletes them).
- :meth:`RunFolder.log_state` is the logs' part of a checkpoint: the byte length of every file under
  ``<run_dir>/log/`` (TorchRL's ``CSVLogger`` appends one ``step,value`` row per call and flushes it), fsynced
  first. :meth:`RunFolder.restore_logs` cuts every log file back to those lengths and removes the files made
  after the checkpoint, so the cycles a resumed run redoes are logged once, as an uninterrupted run logs them.

Example:
    >>> import tempfile
    >>> from pathlib import Path
    >>> run = RunFolder(Path(tempfile.mkdtemp()) / "run").lock()
    >>> run.prepare(resume=True, overwrite=False)          # nothing to resume: a fresh start
    False
    >>> (run.path / "log" / "scalars").mkdir(parents=True)
    >>> _ = (run.path / "log" / "scalars" / "x.csv").write_text("1,0.5\\n")
    >>> state = run.log_state()
    >>> state
    {'scalars/x.csv': 6}
    >>> _ = (run.path / "log" / "scalars" / "x.csv").write_text("1,0.5\\n2,0.7\\n")   # a cycle after it, then a kill
    >>> run.restore_logs(state)                            # no warnings: no row lost
    []
    >>> (run.path / "log" / "scalars" / "x.csv").read_text()
    '1,0.5\\n'
    >>> try:
    ...     RunFolder(run.path).lock()
    ... except RunFolderError as e:
    ...     print(str(e).startswith(f"{run.path} is in use by PID {os.getpid()} on {socket.gethostname()} since"))
    True
    >>> run.release()
"""
from __future__ import annotations

import datetime
import errno
import fcntl
import json
import os
import socket
import sys
from pathlib import Path

__all__ = ["RunFolder", "RunFolderError", "LOCK_FILE", "LOG_DIR"]

LOCK_FILE = ".lock"
LOG_DIR = "log"                 # recipes/train.py's CSVLogger(exp_name="log", log_dir=run_dir)
# what makes a folder hold a run: checkpoints and their pointers, logs, the starts and the result
_RUN_FILES = ("latest", "best", "reached", LOG_DIR, "starts.jsonl", "result.json", "config.json")
_RUN_GLOBS = ("latest-[0-9]*", "best-[0-9]*", "reached-[0-9]*", ".tmp-*")


class RunFolderError(RuntimeError):
    """A run folder this start must not write to (held by another process, or a run that would be started over);
    the message is one line."""


def _utc_now() -> str:
    return datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds")


def _fsync_dir(path: Path) -> None:
    try:
        fd = os.open(path, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)
    except OSError:  # pragma: no cover - some file systems refuse a directory fsync
        pass


class RunFolder:
    """One run folder: its lock, the resume-or-fresh decision, and the logs' state (module docstring).

    Args:
        path: the run folder (made by :meth:`lock` if it is not there).
    """

    def __init__(self, path: str | os.PathLike) -> None:
        self.path = Path(path)
        self._fd: int | None = None
        self._lock_before = None            # the lock file's bytes and stat before this start wrote its own
        self._fork_hook_set = False

    # --- the lock ------------------------------------------------------------------------------------------
    @property
    def lock_path(self) -> Path:
        return self.path / LOCK_FILE

    @property
    def locked(self) -> bool:
        return self._fd is not None

    def holder(self) -> dict | None:
        """What the lock file says of its (last) holder: ``pid``, ``host``, ``started``, ``argv``; None if unreadable."""
        try:
            record = json.loads(self.lock_path.read_text())
        except (OSError, ValueError):
            return None
        return record if isinstance(record, dict) else None

    def lock(self) -> RunFolder:
        """Take the folder's exclusive lock (without waiting) and write this process into the lock file.

        Raises:
            RunFolderError: another process holds the lock (the line names it); nothing was changed.
        """
        if self._fd is not None:
            return self
        if self.path.exists() and not self.path.is_dir():
            raise RunFolderError(f"run_dir {self.path} is a file, not a folder")
        self.path.mkdir(parents=True, exist_ok=True)
        # O_CLOEXEC: no exec'd child (the tester's and the collector's spawn workers, git) inherits it
        try:
            fd = os.open(self.lock_path, os.O_RDWR | os.O_CREAT | os.O_EXCL | os.O_CLOEXEC, 0o644)
            before = None
        except FileExistsError:
            fd = os.open(self.lock_path, os.O_RDWR | os.O_CLOEXEC)
            before = b""
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as e:
            os.close(fd)
            if e.errno not in (errno.EWOULDBLOCK, errno.EAGAIN, errno.EACCES):
                raise RunFolderError(f"cannot lock {self.lock_path}: {e.strerror}") from None
            h = self.holder()
            who = (f"PID {h.get('pid')} on {h.get('host')} since {h.get('started')}" if h
                   else "another process (it has not written its PID yet)")
            raise RunFolderError(f"{self.path} is in use by {who}: a second trainer would mix its checkpoints and "
                                 f"logs with that one's; wait for it to end or use another run_dir") from None
        if before is not None:
            before = (self._read_all(fd), os.fstat(fd))
        self._fd, self._lock_before = fd, before
        record = {"pid": os.getpid(), "host": socket.gethostname(), "started": _utc_now(), "argv": sys.argv[1:]}
        os.ftruncate(fd, 0)
        os.pwrite(fd, (json.dumps(record) + "\n").encode(), 0)
        if not self._fork_hook_set:         # a forked child (mp "fork") drops its copy; the parent keeps the lock
            os.register_at_fork(after_in_child=self._close_in_child)
            self._fork_hook_set = True
        return self

    @staticmethod
    def _read_all(fd: int) -> bytes:
        chunks, offset = [], 0
        while chunk := os.pread(fd, 1 << 16, offset):
            chunks.append(chunk)
            offset += len(chunk)
        return b"".join(chunks)

    def _close_in_child(self) -> None:
        if self._fd is not None:
            try:
                os.close(self._fd)          # not flock(LOCK_UN): that would unlock the parent's lock as well
            except OSError:
                pass
            self._fd = None

    def release(self, *, undo: bool = False) -> None:
        """Drop the lock (the process's end drops it as well). ``undo``: first put the lock file back as it was
        before :meth:`lock` (a refused start leaves the folder as it found it)."""
        if self._fd is None:
            return
        if undo:
            if self._lock_before is None:
                self.lock_path.unlink(missing_ok=True)
            else:
                data, st = self._lock_before
                os.ftruncate(self._fd, 0)
                os.pwrite(self._fd, data, 0)
                os.utime(self._fd, ns=(st.st_atime_ns, st.st_mtime_ns))
        fcntl.flock(self._fd, fcntl.LOCK_UN)
        os.close(self._fd)
        self._fd = None

    def __enter__(self) -> RunFolder:
        return self.lock()

    def __exit__(self, *exc) -> None:
        self.release()

    def __del__(self) -> None:
        fd = getattr(self, "_fd", None)
        if fd is not None:
            try:
                os.close(fd)
            except OSError:
                pass

    def _require_lock(self) -> None:
        if self._fd is None:
            raise RuntimeError(f"{self.path}: lock() the run folder before changing it")

    # --- resume or a fresh start ------------------------------------------------------------------------------
    def run_files(self) -> list[str]:
        """The names in the folder that belong to a run (checkpoints, pointers, logs, starts, result, config)."""
        if not self.path.is_dir():
            return []
        names = {n for n in _RUN_FILES if (self.path / n).exists()}
        for pattern in _RUN_GLOBS:
            names.update(p.name for p in self.path.glob(pattern))
        return sorted(names)

    def has_checkpoint(self) -> bool:
        """Is there a ``latest`` checkpoint to resume (its pointer, or a checkpoint folder the loader falls back to)?"""
        return (self.path / "latest").exists() or any(self.path.glob("latest-[0-9]*"))

    def prepare(self, resume: bool, overwrite: bool = False) -> bool:
        """Decide how this start uses the folder; True: resume its ``latest`` checkpoint.

        ``resume`` with a checkpoint there: resume. ``resume`` without one: a fresh start in the folder (a run
        killed before its first checkpoint starts over; :meth:`restore_logs` of ``{}`` clears its logs).
        ``resume=false`` into a folder that holds a run: refused, unless ``overwrite``, which first moves that
        run's files into ``<run_dir>.old-<UTC time>/`` beside the folder (the lock file stays).

        Raises:
            RunFolderError: a run there and ``resume=false`` without ``overwrite`` (the lock is released and the
                lock file put back: the folder is as it was).
        """
        self._require_lock()
        if resume:
            return self.has_checkpoint()
        found = self.run_files()
        if found:
            if not overwrite:
                self.release(undo=True)
                shown = ", ".join(found[:4]) + (", ..." if len(found) > 4 else "")
                raise RunFolderError(f"{self.path} holds a run ({shown}) and resume=false would start over it: "
                                     f"resume=true continues it, overwrite=true moves it aside first, or use "
                                     f"another run_dir")
            moved = self.move_aside()
            print(f"overwrite=true: the run that was in {self.path} is now in {moved}", flush=True)
        return False

    def move_aside(self) -> Path:
        """Move every entry of the folder but the lock file into a new sibling ``<run_dir>.old-<UTC time>/``."""
        self._require_lock()
        stamp = datetime.datetime.now(datetime.timezone.utc).strftime("%Y%m%dT%H%M%SZ")
        aside = self.path.with_name(f"{self.path.name}.old-{stamp}")
        n = 1
        while aside.exists():
            aside = self.path.with_name(f"{self.path.name}.old-{stamp}-{n}")
            n += 1
        aside.mkdir()
        for entry in sorted(self.path.iterdir()):
            if entry.name != LOCK_FILE:
                os.rename(entry, aside / entry.name)
        _fsync_dir(aside)
        _fsync_dir(self.path)
        return aside

    def write_text(self, name: str, text: str) -> Path:
        """Write ``<run_dir>/<name>`` atomically (a temporary file, fsynced, renamed over it).

        Raises:
            RunFolderError: the write failed (a full disk: one line with the file and the errno); the file is as it
                was and no temporary file is left.
        """
        self._require_lock()
        target = self.path / name
        tmp = target.with_name(f".{target.name}.tmp")
        try:
            with open(tmp, "w") as f:
                f.write(text)
                f.flush()
                os.fsync(f.fileno())
            os.replace(tmp, target)
        except OSError as e:
            tmp.unlink(missing_ok=True)
            code = errno.errorcode.get(e.errno, str(e.errno)) if e.errno is not None else "?"
            raise RunFolderError(f"cannot write {target}: {e.strerror or e} [errno {e.errno} {code}]") from None
        return target

    # --- the logs' state ------------------------------------------------------------------------------------
    @property
    def log_dir(self) -> Path:
        return self.path / LOG_DIR

    def _log_files(self) -> dict[str, Path]:
        if not self.log_dir.is_dir():
            return {}
        return {p.relative_to(self.log_dir).as_posix(): p for p in sorted(self.log_dir.rglob("*")) if p.is_file()}

    def log_state(self) -> dict[str, int]:
        """The byte length of every log file (relative to ``<run_dir>/log``), each fsynced first: the logs' part
        of a checkpoint (plain JSON). The logger must have flushed its rows (TorchRL's CSVLogger does per row)."""
        state = {}
        dirs = set()
        for rel, p in self._log_files().items():
            fd = os.open(p, os.O_RDONLY)
            try:
                os.fsync(fd)
                state[rel] = os.fstat(fd).st_size
            finally:
                os.close(fd)
            dirs.add(p.parent)
        for d in dirs:                      # the new files' names as well
            _fsync_dir(d)
        return state

    def restore_logs(self, state: dict[str, int] | None) -> list[str]:
        """Rewind the logs to a checkpoint's :meth:`log_state`: files longer are cut back, files made after it
        removed. ``None`` (a checkpoint from before log states): the logs are left as they are.

        Returns:
            Warnings (one line each) of log files shorter than, or missing from, the checkpoint's state (rows lost
            outside this process); the files are left as they are.
        """
        self._require_lock()
        if state is None:
            return ["the checkpoint holds no log state (written before it was kept): the logs are not rewound, "
                    "the cycles redone since it may be logged twice"]
        warnings = []
        files = self._log_files()
        for rel, p in files.items():
            if rel not in state:
                p.unlink()
            else:
                size = p.stat().st_size
                if size > state[rel]:
                    os.truncate(p, state[rel])
                elif size < state[rel]:
                    warnings.append(f"log/{rel} is shorter than at the checkpoint ({size} < {state[rel]} bytes): "
                                    f"rows were lost")
        for rel in sorted(set(state) - set(files)):
            warnings.append(f"log/{rel} is missing: its rows up to the checkpoint are lost")
        return warnings
