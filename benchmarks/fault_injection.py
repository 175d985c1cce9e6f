"""Attack tiny FetchPush training runs and count what survives (issue 50): kills, corruptions, concurrent starts.

    MUJOCO_GL=egl python benchmarks/fault_injection.py                    # 20 kills, every corruption, 4 double starts
    MUJOCO_GL=egl python benchmarks/fault_injection.py --kills 6 --concurrent 2 --e2e 1 --seed 3   # a quick check

- **kills**: ``recipes/train.py`` is killed with SIGKILL, alternately at a random time (seeded by ``--seed``: drawn
  uniformly over the first 60 % of what the start has left to do, its start-up and the cycles after the last
  checkpoint, at the reference run's pace) and during a checkpoint's write (the folder is polled every millisecond
  for a checkpoint's temporary folder ``.tmp-*`` or a pointer being replaced, and the trainer killed as soon as one
  appears). Each kill is followed by a start of the same command, which may itself be killed; a chain
  of kills ends with a start that runs to the end. A kill *survives* when every start after it resumed (or started
  afresh, if no checkpoint had been written) and the chain's completed run logs, in every CSV file, exactly what an
  uninterrupted reference run of the same seed logs (the ``time/*`` files by their steps only: their seconds differ).
- **corruptions**: each file of the reference run's newest checkpoint (``state.json``, ``state.safetensors``,
  ``manifest.json``, every file of ``replay/``) and the ``latest`` pointer is, in a fresh copy of the run, truncated
  to half, 16 bytes flipped (in place: hard-linked replay chunks are damaged in every checkpoint that shares them),
  deleted, or replaced by a pickle whose loading would create a marker file. Then the checkpoint is loaded as
  ``recipes/train.py`` loads it (``load_checkpoint``, then the replay buffer's ``load_from``). *Detected*: the loader
  refuses it with a message naming the file and falls back to an intact checkpoint, or errors clearly (a
  ``CheckpointError`` naming it). ``--e2e`` of the cases (drawn with ``--seed``) are also resumed through
  ``recipes/train.py``, which must run to the end and log what the reference logs.
- **concurrent starts**: two trainers on one run folder, alternately started at the same instant, and the second
  started while the first (holding the folder, after its first checkpoint) is stopped with SIGSTOP, so the
  folder can be compared before and after the refused start. *Refused*: exactly one runs to the end, the other exits
  non-zero with one line naming the holder's PID, changes no file (the paused case), and the run's logs equal the
  reference's.

For all of them: marker files created by a pickle (must be 0), log rows logged twice (0), runs lost (a run that
could not be resumed or completed after an attack, 0). Prints a table, and one JSON line last.
"""
from __future__ import annotations

import argparse
import hashlib
import json
import os
import pickle
import random
import shutil
import signal
import subprocess
import sys
import tempfile
import time
import warnings
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("LP_NUM_THREADS", "0")

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import machine  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
TINY = ["experiment=small", "task=FetchPush", "episodes=4", "updates_per_episode=2", "warmup_steps=100",
        "eval_episodes=4", "batch_size=32", "buffer_episodes=40", "hidden=32", "threads=1", "method=hgg"]
ENV = {**os.environ, "MUJOCO_GL": "egl", "PYTHONUNBUFFERED": "1",
       "PYTHONPATH": os.pathsep.join(filter(None, [str(ROOT), os.environ.get("PYTHONPATH")]))}


def cmd(run_dir: Path, seed: int) -> list[str]:
    return [sys.executable, str(ROOT / "recipes" / "train.py"), *TINY, f"seed={seed}", f"run_dir={run_dir}"]


def logs(run_dir: Path) -> dict[str, list[str]]:
    root = Path(run_dir) / "log" / "scalars"
    out = {}
    for p in sorted(root.rglob("*.csv")) if root.is_dir() else []:
        rel = p.relative_to(root).as_posix()
        rows = p.read_text().splitlines()
        out[rel] = [r.split(",")[0] for r in rows] if rel.startswith("time/") else rows
    return out


def duplicated_rows(run_dir: Path) -> int:
    """Rows whose step another row of the same CSV file already has."""
    n = 0
    for rows in logs(run_dir).values():
        steps = [r.split(",")[0] for r in rows]
        n += len(steps) - len(set(steps))
    return n


def tree_hash(path: Path) -> dict:
    return {p.relative_to(path).as_posix(): ("dir",) if p.is_dir() and not p.is_symlink()
            else (hashlib.sha256(p.read_bytes()).hexdigest(), p.stat().st_mtime_ns) for p in sorted(path.rglob("*"))}


class Payload:
    def __init__(self, marker: Path) -> None:
        self.marker = marker

    def __reduce__(self):
        return (os.system, (f"touch {self.marker}",))


# --- kills ------------------------------------------------------------------------------------------------------
def _in_write(run: Path) -> bool:
    try:
        return any(e.name.startswith(".tmp-") or (e.name.startswith(".") and e.name.endswith(".tmp"))
                   for e in os.scandir(run))
    except FileNotFoundError:
        return False


def checkpointed(run: Path) -> int:
    try:
        return int((run / "latest").read_text().strip().rsplit("-", 1)[-1])
    except (OSError, ValueError):
        return 0


def kill_chain(run: Path, seed: int, modes: list[str], rng: random.Random, timing: dict, ref_logs: dict) -> dict:
    """Start, kill (each mode of ``modes`` in turn), start again ...; then run to the end and compare the logs.

    A random kill comes at a time drawn uniformly over what this start has left to do: its start-up and the cycles
    after the last checkpoint, at the reference run's pace (``timing``: ``startup`` and ``per_cycle`` seconds)."""
    tried, notes, lost = [], [], False
    for mode in modes:
        t0 = time.perf_counter()
        left = timing["cycles"] - checkpointed(run)
        proc = subprocess.Popen(cmd(run, seed), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=ENV)
        killed_at = None
        if mode == "random":
            delay = rng.uniform(0.05, 0.6) * (timing["startup"] + left * timing["per_cycle"])
            try:
                proc.wait(timeout=delay)
            except subprocess.TimeoutExpired:
                proc.kill()
                killed_at = f"t={delay:.1f}s"
        else:                                   # during the n-th checkpoint write this start sees
            skip, seen, was = rng.randrange(0, max(1, min(4, left))), 0, False
            while proc.poll() is None:
                now = _in_write(run)
                if now and not was:
                    if seen == skip:
                        proc.kill()
                        killed_at = f"write #{seen + 1}"
                        break
                    seen += 1
                was = now
                time.sleep(0.001)
        out, err = proc.communicate()
        resumed = "resumed from" in out
        if killed_at is None:                   # it ended first: not a kill; a failure is a lost run
            if proc.returncode != 0:
                lost = True
                notes.append(f"start failed rc={proc.returncode}: {err.strip().splitlines()[-1:]}")
            break
        if proc.returncode != -signal.SIGKILL:
            lost = True
            notes.append(f"rc {proc.returncode} instead of SIGKILL: {err.strip().splitlines()[-1:]}")
        if tried and tried[-1]["after_a_checkpoint"] and not resumed and "cycle" in out:
            lost = True                          # a checkpoint was there and this start did not resume it
            notes.append("a start after a kill did not resume")
        pointer = run / "latest"
        tried.append({"mode": mode, "at": killed_at, "seconds": round(time.perf_counter() - t0, 1),
                      "after_a_checkpoint": pointer.exists() or any(run.glob("latest-0*"))})
    p = subprocess.run(cmd(run, seed), capture_output=True, text=True, env=ENV, timeout=900)
    completed = p.returncode == 0
    if not completed:
        lost = True
        notes.append(f"final start rc={p.returncode}: {p.stderr.strip().splitlines()[-1:]}")
    elif tried and tried[-1]["after_a_checkpoint"] and "resumed from" not in p.stdout:
        lost = True
        notes.append("the final start did not resume")
    same = completed and logs(run) == ref_logs
    return {"kills": tried, "completed": completed, "logs_equal": same, "lost": lost, "notes": notes,
            "duplicated_rows": duplicated_rows(run) if run.exists() else 0}


# --- corruptions --------------------------------------------------------------------------------------------------
def damage(path: Path, how: str, marker: Path) -> None:
    if how == "truncate":
        os.truncate(path, path.stat().st_size // 2)
    elif how == "flip":
        with open(path, "r+b") as f:            # in place: a hard-linked chunk is damaged wherever it is linked
            data = bytearray(f.read())
            mid = max(0, len(data) // 2 - 8)
            f.seek(mid)
            f.write(bytes(b ^ 0xFF for b in data[mid:mid + 16]))
    elif how == "delete":
        path.unlink()
    elif how == "pickle":
        path.unlink()
        path.write_bytes(pickle.dumps(Payload(marker)))
    else:
        raise ValueError(how)


def load_like_train(run: Path):
    """What recipes/train.py does on resume: the checkpoint (fallback included), then its replay folder."""
    import logging

    from bbhgg.replay import HindsightReplayBuffer, goal_reward
    from bbhgg.train import load_checkpoint

    logging.getLogger("torchrl").setLevel(logging.WARNING)      # no "Initialized LazyTensorStorage" per case

    state, folder = load_checkpoint(run)
    meta = json.loads((folder / "replay" / "replay.json").read_bytes())
    rb = HindsightReplayBuffer(goal_reward(), horizon=meta["horizon"], capacity_episodes=meta["capacity_episodes"],
                               energy=meta["sampler"] == "energy")
    rb.load_from(folder / "replay", verify=False)
    return folder


def corruption_case(ref: Path, work: Path, rel: str, how: str, marker: Path) -> dict:
    from bbhgg.train import CheckpointError

    run = work / "run"
    shutil.rmtree(work, ignore_errors=True)
    shutil.copytree(ref, run, symlinks=True, copy_function=shutil.copy2)
    _relink(ref, run)
    newest = (ref / "latest").read_text().strip()
    damage(run / rel, how, marker)
    name = rel
    with warnings.catch_warnings(record=True) as w:
        warnings.simplefilter("always")
        try:
            folder = load_like_train(run)
            outcome, message = f"fell back to {folder.name}", "\n".join(str(x.message) for x in w)
            ok = (name in message if rel != "latest" else "pointer latest" in message) and \
                (rel == "latest" or folder.name != newest)
        except CheckpointError as e:
            outcome, message = "error", "\n".join([*(str(x.message) for x in w), str(e)])
            ok = name in message
        except Exception as e:  # noqa: BLE001 - anything else is an unclear error: not a detection
            outcome, message, ok = f"unclear {type(e).__name__}", str(e), False
    return {"file": rel, "damage": how, "detected": bool(ok), "outcome": outcome,
            "message": message.splitlines()[0][:200] if message else ""}


def _relink(ref: Path, run: Path) -> None:
    """copytree copies hard links as separate files: link the copy's replay chunks as the reference's are linked."""
    by_inode: dict[tuple, Path] = {}
    for p in sorted(ref.rglob("chunk-*.safetensors")):
        st = p.stat()
        key = (st.st_dev, st.st_ino)
        target = run / p.relative_to(ref)
        if key in by_inode:
            target.unlink()
            os.link(by_inode[key], target)
        else:
            by_inode[key] = target


def e2e_case(ref: Path, work: Path, rel: str, how: str, marker: Path, seed: int, ref_logs: dict) -> dict:
    """Damage a copy of the finished reference run, then start the same command: it resumes from the checkpoint it
    falls back to and redoes the cycles since, and its logs must equal the reference's (or it errors clearly)."""
    run = work / "run"
    shutil.rmtree(work, ignore_errors=True)
    shutil.copytree(ref, run, symlinks=True)
    _relink(ref, run)
    (run / ".lock").unlink(missing_ok=True)
    (run / "result.json").unlink(missing_ok=True)
    newest = (run / "latest").read_text().strip()
    damage(run / rel, how, marker)
    # the reference ended at its last checkpoint: to redo something, resume with the checkpoint it falls back to
    p = subprocess.run(cmd(run, seed), capture_output=True, text=True, env=ENV, timeout=900)
    fell_back = rel == "latest" or ("resumed from" in p.stdout and newest not in p.stdout.split("resumed from")[1]
                                    .splitlines()[0])
    clear_error = p.returncode != 0 and "Traceback" not in p.stderr and rel in p.stderr
    good = (p.returncode == 0 and fell_back and logs(run) == ref_logs) or clear_error
    return {"file": rel, "damage": how, "ok": bool(good), "rc": p.returncode,
            "outcome": "resumed and logs equal" if p.returncode == 0 and good else
            ("clear error" if clear_error else "FAILED"), "duplicated_rows": duplicated_rows(run)}


# --- concurrent starts --------------------------------------------------------------------------------------------
def concurrent_case(run: Path, seed: int, mode: str, ref_logs: dict) -> dict:
    notes = []
    if mode == "race":
        procs = [subprocess.Popen(cmd(run, seed), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=ENV)
                 for _ in range(2)]
        outs = [pr.communicate(timeout=900) for pr in procs]
        codes = [pr.returncode for pr in procs]
        unchanged = None
    else:                                       # the holder paused after its first checkpoint
        first = subprocess.Popen(cmd(run, seed), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=ENV)
        deadline = time.time() + 600
        while first.poll() is None and not (run / "latest").exists() and time.time() < deadline:
            time.sleep(0.01)
        first.send_signal(signal.SIGSTOP)
        try:
            time.sleep(0.2)                     # let a write in flight (none: it is stopped) settle in the listing
            before = tree_hash(run)
            second = subprocess.run(cmd(run, seed), capture_output=True, text=True, env=ENV, timeout=900)
            unchanged = tree_hash(run) == before
        finally:
            first.send_signal(signal.SIGCONT)
        out1 = first.communicate(timeout=900)
        procs, outs = [first, second], [out1, (second.stdout, second.stderr)]
        codes = [first.returncode, second.returncode]
    winners = [i for i, c in enumerate(codes) if c == 0]
    refused = False
    if len(winners) == 1:
        loser = 1 - winners[0]
        lines = (outs[loser][0] + outs[loser][1]).strip().splitlines()
        refused = (codes[loser] != 0 and len(lines) == 1 and f"in use by PID {procs[winners[0]].pid}" in lines[0])
        if not refused:
            notes.append(f"the refused start said: {lines[-3:]}")
    else:
        notes.append(f"exit codes {codes}")
    same = logs(run) == ref_logs
    starts = len((run / "starts.jsonl").read_text().splitlines()) if (run / "starts.jsonl").exists() else 0
    ok = refused and same and starts == 1 and unchanged is not False
    return {"mode": mode, "refused": bool(ok), "codes": codes, "logs_equal": same, "unchanged": unchanged,
            "starts_recorded": starts, "notes": notes, "duplicated_rows": duplicated_rows(run),
            "lost": len(winners) == 0}


def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--kills", type=int, default=20, help="SIGKILLs in all (half at random times, half in writes)")
    ap.add_argument("--kills-per-chain", type=int, default=5, help="kills before a chain's run is let finish")
    ap.add_argument("--seed", type=int, default=0, help="seed of the random kill times and the drawn cases")
    ap.add_argument("--run-seed", type=int, default=0, help="the training runs' seed")
    ap.add_argument("--concurrent", type=int, default=4, help="double starts (alternately racing and paused)")
    ap.add_argument("--e2e", type=int, default=3, help="corruption cases also resumed through recipes/train.py")
    ap.add_argument("--out", type=Path, default=None, help="scratch folder (default: a temporary one, removed)")
    args = ap.parse_args(argv)
    rng = random.Random(args.seed)
    root = Path(args.out or tempfile.mkdtemp(prefix="fault_injection_"))
    root.mkdir(parents=True, exist_ok=True)
    markers = root / "markers"
    markers.mkdir(exist_ok=True)
    t_all = time.perf_counter()

    # the reference: one uninterrupted run
    ref = root / "reference"
    shutil.rmtree(ref, ignore_errors=True)
    t0 = time.perf_counter()
    proc = subprocess.Popen(cmd(ref, args.run_seed), stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            env=ENV)
    lines = []
    stamps = []                             # when each cycle's line came
    for line in proc.stdout:
        lines.append(line)
        if "] epoch " in line:
            stamps.append(time.perf_counter() - t0)
    proc.stdout.close()
    proc.wait()
    err = "".join(lines)
    ref_wall = time.perf_counter() - t0
    if proc.returncode != 0 or len(stamps) < 2:
        raise SystemExit(f"the reference run failed: {err.strip().splitlines()[-1:]}")
    per_cycle = (stamps[-1] - stamps[0]) / (len(stamps) - 1)
    timing = {"cycles": len(stamps), "per_cycle": per_cycle, "startup": max(0.0, stamps[0] - per_cycle)}
    ref_logs = logs(ref)
    print(f"reference run: {ref_wall:.1f} s ({timing['startup']:.1f} s start-up, {per_cycle:.2f} s per cycle), "
          f"{len(ref_logs)} CSV files, latest -> {(ref / 'latest').read_text().strip()}", flush=True)

    # kills
    modes = ["random" if i % 2 == 0 else "write" for i in range(args.kills)]
    chains = []
    i = 0
    while sum(len(c["kills"]) for c in chains) < args.kills and i < 4 * args.kills:
        left = args.kills - sum(len(c["kills"]) for c in chains)
        take = modes[len(modes) - left:][:min(args.kills_per_chain, left)]
        run = root / f"kill-{i:02d}"
        shutil.rmtree(run, ignore_errors=True)
        c = kill_chain(run, args.run_seed, take, rng, timing, ref_logs)
        chains.append(c)
        print(f"kill chain {i}: " + ", ".join(f"{k['mode']}@{k['at']}" for k in c["kills"])
              + f" | completed {c['completed']} logs equal {c['logs_equal']}"
              + (f" | {c['notes']}" if c["notes"] else ""),
              flush=True)
        i += 1
    kills_tried = sum(len(c["kills"]) for c in chains)
    kills_survived = sum(len(c["kills"]) for c in chains if c["logs_equal"] and not c["lost"])
    by_mode = {m: [sum(1 for c in chains for k in c["kills"] if k["mode"] == m and c["logs_equal"] and not c["lost"]),
                   sum(1 for c in chains for k in c["kills"] if k["mode"] == m)] for m in ("random", "write")}

    # corruptions
    newest = (ref / "latest").read_text().strip()
    files = [f"{newest}/state.json", f"{newest}/state.safetensors", f"{newest}/manifest.json",
             *sorted(f"{newest}/replay/{p.name}" for p in (ref / newest / "replay").iterdir()), "latest"]
    cases = []
    for rel in files:
        for how in ("truncate", "flip", "delete", "pickle"):
            c = corruption_case(ref, root / "corrupt", rel, how, markers / f"corrupt-{len(cases)}")
            cases.append(c)
    for c in cases:
        print(f"corruption {c['file']:<55} {c['damage']:<9} detected {str(c['detected']):<5} {c['outcome']}: "
              f"{c['message'][:100]}", flush=True)
    e2e = []
    for rel, how in rng.sample([(c["file"], c["damage"]) for c in cases], min(args.e2e, len(cases))):
        c = e2e_case(ref, root / "e2e", rel, how, markers / f"e2e-{len(e2e)}", args.run_seed, ref_logs)
        e2e.append(c)
        print(f"corruption resumed by train.py: {rel} {how}: {c['outcome']}", flush=True)

    # concurrent starts
    conc = []
    for j in range(args.concurrent):
        run = root / f"concurrent-{j:02d}"
        shutil.rmtree(run, ignore_errors=True)
        c = concurrent_case(run, args.run_seed, "race" if j % 2 == 0 else "paused", ref_logs)
        conc.append(c)
        print(f"concurrent start {j} ({c['mode']}): refused {c['refused']} codes {c['codes']} logs equal "
              f"{c['logs_equal']} unchanged {c['unchanged']}" + (f" | {c['notes']}" if c["notes"] else ""), flush=True)

    executed = len(list(markers.iterdir()))
    duplicated = (sum(c["duplicated_rows"] for c in chains) + sum(c["duplicated_rows"] for c in conc)
                  + sum(c["duplicated_rows"] for c in e2e))
    lost = (sum(1 for c in chains if c["lost"]) + sum(1 for c in conc if c["lost"])
            + sum(1 for c in e2e if c["outcome"] == "FAILED"))
    detected = sum(c["detected"] for c in cases)
    out = {"benchmark": "fault_injection", "task": "FetchPush", "method": "hgg", "config": TINY,
           "seed": args.seed, "reference_run_seconds": round(ref_wall, 1),
           "kills_survived": kills_survived, "kills_tried": kills_tried,
           "kills_random_survived_tried": by_mode["random"], "kills_in_write_survived_tried": by_mode["write"],
           "kill_chains": len(chains),
           "corruptions_detected": detected, "corruptions_tried": len(cases),
           "corruptions_fell_back": sum(c["outcome"].startswith("fell back") for c in cases),
           "corruptions_errored": sum(c["outcome"] == "error" for c in cases),
           "corruptions_resumed_by_train_ok": sum(c["ok"] for c in e2e), "corruptions_resumed_by_train": len(e2e),
           "concurrent_refused": sum(c["refused"] for c in conc), "concurrent_tried": len(conc),
           "code_executed": executed, "log_rows_duplicated": duplicated, "runs_lost": lost,
           "wall_seconds": round(time.perf_counter() - t_all, 1), "machine": machine()}
    print("\n| attack | passed / tried |\n|---|---|")
    print(f"| SIGKILL at random times | {by_mode['random'][0]} / {by_mode['random'][1]} |")
    print(f"| SIGKILL during checkpoint writes | {by_mode['write'][0]} / {by_mode['write'][1]} |")
    print(f"| corruptions detected | {detected} / {len(cases)} |")
    print(f"| corruptions resumed by train.py | {out['corruptions_resumed_by_train_ok']} / {len(e2e)} |")
    print(f"| concurrent starts refused | {out['concurrent_refused']} / {len(conc)} |")
    print(f"| code executed / log rows duplicated / runs lost | {executed} / {duplicated} / {lost} |", flush=True)
    if args.out is None:
        shutil.rmtree(root, ignore_errors=True)
    print(json.dumps(out), flush=True)
    return out


if __name__ == "__main__":
    main()
