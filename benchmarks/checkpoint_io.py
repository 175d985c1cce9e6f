"""What a checkpoint costs per cycle at FetchMovingObstacle scale: bytes written and seconds, new format vs TorchRL's.

Builds the replay buffer of a FetchMovingObstacle ``bbox_hgg`` run (the keys, shapes and dtypes recipes/train.py
stores, read from a 2-step rollout of the task's env with the method's transforms) and the run's networks
(actor / critic, their targets, the normaliser, both Adam states), then simulates ``--cycles`` cycles of
``--episodes`` random episodes each: extend, then one checkpoint (``save_checkpoint`` with the replay's
incremental chunks), and the same buffer written by TorchRL's ``ReplayBuffer.dumps`` (the format before) into a
scratch folder. Prints one line per cycle and one JSON line last::

    MUJOCO_GL=egl python benchmarks/checkpoint_io.py                       # 10 000-episode buffer, 5 cycles
    MUJOCO_GL=egl python benchmarks/checkpoint_io.py --buffer-episodes 500 --cycles 2   # a quick check

Targets (issue 50): at most 10 MB written per cycle, and the write at most 2 % of a ~30 s cycle (0.6 s).
"""
from __future__ import annotations

import argparse
import json
import os
import shutil
import tempfile
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("LP_NUM_THREADS", "0")

import torch  # noqa: E402
from tensordict import TensorDict  # noqa: E402


def _du(path: Path) -> int:
    """Bytes of the files under ``path`` that are not hard links made earlier (link count 1 = written now)."""
    return sum(p.stat().st_size for p in path.rglob("*") if p.is_file() and p.stat().st_nlink == 1)


def _all_bytes(path: Path) -> int:
    return sum(p.stat().st_size for p in path.rglob("*") if p.is_file())


def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--buffer-episodes", type=int, default=10_000)
    ap.add_argument("--episodes", type=int, default=50, help="episodes per cycle")
    ap.add_argument("--cycles", type=int, default=5)
    ap.add_argument("--cycle-seconds", type=float, default=30.0, help="the cycle time the 2 %% target refers to")
    ap.add_argument("--no-old", action="store_true", help="skip TorchRL's dumps for comparison")
    ap.add_argument("--out", type=Path, default=None, help="scratch folder (default: a temporary one)")
    args = ap.parse_args(argv)

    from bbhgg.replay import HindsightReplayBuffer
    from bbhgg.train import parse_config
    from bbhgg.train.builder import make_agent, make_task_env, policy_keys, reward_fn
    from bbhgg.train.checkpoint import list_checkpoints, save_checkpoint
    from bbhgg.train.update import make_optimizers

    cfg = parse_config({"task": {"name": "FetchMovingObstacle"}, "method": {"name": "bbox_hgg"},
                        "buffer_episodes": args.buffer_episodes, "episodes": args.episodes, "threads": 1})
    torch.set_num_threads(2)
    env = make_task_env(cfg, 1, 0)
    horizon = env.base_env.horizon
    stored = sorted(set(policy_keys(cfg)) | {"achieved_goal", "action", "collision"})
    keys = [*stored, ("next", "reward"), ("next", "done"), ("next", "terminated"),
            *[("next", k) for k in stored if k != "action"]]
    probe = env.rollout(2, break_when_any_done=False).select(*keys, strict=False)[0, 0]      # one step's row
    agent = make_agent(cfg, env)
    env.close()
    opt_a, opt_c = make_optimizers(agent.loss, cfg.learner.lr_actor, cfg.learner.lr_critic)
    for p in agent.loss.parameters():                 # Adam moments of realistic size
        p.grad = torch.zeros_like(p)
    opt_a.step()
    opt_c.step()
    state = {"loss": agent.loss.state_dict(), "opt_actor": opt_a.state_dict(), "opt_critic": opt_c.state_dict(),
             "counters": {"cycle": 0}, "rng": {"torch": torch.get_rng_state()}}

    def batch(n: int, first: int) -> TensorDict:
        td = probe.expand(n, horizon).clone()
        for key, v in td.items(include_nested=True, leaves_only=True):
            if v.is_floating_point():
                v.copy_(torch.randn_like(v))
        done = torch.arange(horizon).eq(horizon - 1).expand(n, horizon)[..., None]
        td["next", "done"] = done.clone()
        td["next", "terminated"] = torch.zeros_like(done)
        return td

    rb = HindsightReplayBuffer(reward_fn(cfg, 0.05), horizon=horizon, capacity_episodes=args.buffer_episodes,
                               batch_size=cfg.batch_size)
    root = Path(args.out or tempfile.mkdtemp(prefix="checkpoint_io_"))
    run, old_dir = root / "run", root / "old"
    rows = []
    for cycle in range(1, args.cycles + 1):
        rb.extend_episodes(batch(args.episodes, cycle))
        state["counters"]["cycle"] = cycle
        t = time.perf_counter()
        folder = save_checkpoint(run, cycle, state, extra_dirs={
            "replay": lambda p: rb.save_to(p, link_from=[c / "replay" for c in list_checkpoints(run)])})
        secs = time.perf_counter() - t
        row = {"cycle": cycle, "bytes_written": _du(folder), "bytes_referenced": _all_bytes(folder),
               "seconds": round(secs, 4), "replay_episodes": rb.n_episodes}
        if not args.no_old:
            shutil.rmtree(old_dir, ignore_errors=True)
            old_dir.mkdir(parents=True)
            t = time.perf_counter()
            with open(old_dir / "state.pt", "wb") as f:
                torch.save(state, f)
                f.flush()
                os.fsync(f.fileno())
            rb.dumps(old_dir / "replay")          # TorchRL's format of the replay buffer before this change
            row.update(old_bytes_written=_all_bytes(old_dir), old_seconds=round(time.perf_counter() - t, 4))
        rows.append(row)
        print(json.dumps(row), flush=True)
    steady = rows[1:] or rows                     # the first cycle also writes the state's first chunk set
    mean = lambda k: sum(r[k] for r in steady) / len(steady)  # noqa: E731
    out = {"benchmark": "checkpoint_io", "task": "FetchMovingObstacle", "method": "bbox_hgg",
           "buffer_episodes": args.buffer_episodes, "episodes_per_cycle": args.episodes, "horizon": horizon,
           "cycles": args.cycles, "row_keys": len(list(probe.keys(True, True))),
           "bytes_per_cycle": int(mean("bytes_written")), "mb_per_cycle": round(mean("bytes_written") / 1e6, 3),
           "seconds_per_checkpoint": round(mean("seconds"), 4),
           "share_of_cycle": round(mean("seconds") / args.cycle_seconds, 5),
           "meets_10mb": mean("bytes_written") <= 10e6, "meets_2pct": mean("seconds") <= 0.02 * args.cycle_seconds}
    if not args.no_old:
        out.update(old_bytes_per_cycle=int(mean("old_bytes_written")),
                   old_mb_per_cycle=round(mean("old_bytes_written") / 1e6, 3),
                   old_seconds_per_checkpoint=round(mean("old_seconds"), 4))
    if args.out is None:
        shutil.rmtree(root, ignore_errors=True)
    print(json.dumps(out), flush=True)
    return out


if __name__ == "__main__":
    main()
