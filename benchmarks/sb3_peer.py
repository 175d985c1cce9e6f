"""The peer: stable-baselines3 DDPG + HER trained on OUR FetchPush through :class:`bbhgg.envs.gym_adapter.GoalEnvAdapter`.

Set-up as in the team's SB3 peer notes (``shared/reference/sb3-peer.md``) (there on gymnasium-robotics' FetchPush-v4), except
gamma 0.98 (ours): ``MultiInputPolicy``, ``HerReplayBuffer`` (future, n_sampled_goal 4), net [256, 256, 256],
batch 256, lr 1e-3, tau 0.05, ``NormalActionNoise`` sigma 0.2 on all 4 action dims, learning_starts 1000, no
observation normalisation. Two update schedules:

* default: ``train_freq=1, gradient_steps=1`` (SB3's; one update per env step);
* ``--gradient-steps-per-episode K``: ``train_freq=(1, "episode"), gradient_steps=K`` (ours: K = 20).

The run stops after ``--episodes`` episodes (T = 50 steps each) or once ``--budget-s`` of wall-clock (from the
start of ``learn()``, eval included) has passed. Every ``--eval-every-episodes`` episodes, and once at the end,
the deterministic policy plays ``--eval-episodes`` episodes on a separate adapter (the same episodes every
time: seed ``--eval-seed``, default seed + 10000); success = ``is_success`` at the episode's last step. Evals run
between learning iterations (after the updates of the episode that reached the checkpoint), and their time is
excluded from ``train_wall_clock_s``; ``env_steps_per_s`` and ``updates_per_s`` are cumulative over it.

Writes ``OUT/progress.csv`` (one row per eval) and ``OUT/summary.json``; prints a progress line per eval and,
last, one JSON line.

    pip install -e ".[peer]"
    MUJOCO_GL=egl python benchmarks/sb3_peer.py --episodes 2000 --seed 0 --threads 1 [--gradient-steps-per-episode 20]
"""
from __future__ import annotations

import argparse
import csv
import json
import os
import sys
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")
sys.path.insert(0, str(Path(__file__).parent))

import gymnasium  # noqa: E402
import mujoco  # noqa: E402
import numpy as np  # noqa: E402
import stable_baselines3 as sb3  # noqa: E402
import torch  # noqa: E402
from _common import emit, machine  # noqa: E402
from stable_baselines3.common.callbacks import BaseCallback  # noqa: E402
from stable_baselines3.common.noise import NormalActionNoise  # noqa: E402

from bbhgg.envs.gym_adapter import GoalEnvAdapter  # noqa: E402

TASK = "FetchPush"
COLUMNS = ["episodes", "env_steps", "updates", "train_wall_clock_s", "wall_clock_s", "eval_success", "eval_return",
           "rollout_success", "env_steps_per_s", "updates_per_s"]


def evaluate(model, env: GoalEnvAdapter, n: int, seed: int) -> tuple[float, float]:
    """Mean success at the last step and mean return of ``n`` deterministic episodes (the same ones every call)."""
    wins, returns = 0, 0.0
    for i in range(n):
        obs, _ = env.reset(seed=seed if i == 0 else None)
        truncated, terminated = False, False
        while not (truncated or terminated):
            action, _ = model.predict(obs, deterministic=True)
            obs, reward, terminated, truncated, info = env.step(action)
            returns += reward
        wins += bool(info["is_success"])
    return wins / n, returns / n


class Checkpoints(BaseCallback):
    """Counts episodes, evaluates every ``every`` episodes between learning iterations, stops at the budget."""

    def __init__(self, args, eval_env: GoalEnvAdapter, eval_seed: int, csv_path: Path) -> None:
        super().__init__()
        self.args, self.eval_env, self.eval_seed = args, eval_env, eval_seed
        self.episodes, self.next_eval, self.eval_s, self.rows = 0, args.eval_every_episodes, 0.0, []
        self.stopped_by = "episodes"
        self.csv_path = csv_path

    def _on_training_start(self) -> None:
        self.t0 = time.perf_counter()
        with open(self.csv_path, "w", newline="") as f:
            csv.writer(f).writerow(COLUMNS)

    def _on_step(self) -> bool:
        self.episodes += int(np.sum(self.locals["dones"]))
        if self.args.budget_s is not None and time.perf_counter() - self.t0 > self.args.budget_s:
            self.stopped_by = "budget"
            return False
        return True

    def _on_rollout_start(self) -> None:  # after the previous iteration's updates
        if self.args.eval_every_episodes > 0 and self.episodes >= self.next_eval:
            self.checkpoint()
            while self.next_eval <= self.episodes:
                self.next_eval += self.args.eval_every_episodes

    def _on_training_end(self) -> None:
        if not self.rows or self.rows[-1]["env_steps"] != self.model.num_timesteps:
            self.checkpoint()

    def checkpoint(self) -> None:
        t_eval = time.perf_counter()
        train_s = t_eval - self.t0 - self.eval_s
        success, ret = evaluate(self.model, self.eval_env, self.args.eval_episodes, self.eval_seed)
        self.eval_s += time.perf_counter() - t_eval
        steps, updates = self.model.num_timesteps, self.model._n_updates
        buf = self.model.ep_success_buffer
        row = dict(episodes=self.episodes, env_steps=steps, updates=updates, train_wall_clock_s=round(train_s, 2),
                   wall_clock_s=round(time.perf_counter() - self.t0, 2), eval_success=success,
                   eval_return=round(ret, 3), rollout_success=round(float(np.mean(buf)), 3) if buf else None,
                   env_steps_per_s=round(steps / train_s, 2), updates_per_s=round(updates / train_s, 2))
        self.rows.append(row)
        with open(self.csv_path, "a", newline="") as f:
            csv.writer(f).writerow([row[c] for c in COLUMNS])
        print(f"ep {row['episodes']:>6}  steps {steps:>8}  updates {updates:>8}  train {row['train_wall_clock_s']:>8.1f} s"
              f"  wall {row['wall_clock_s']:>8.1f} s  eval success {success:.3f}  return {ret:7.2f}"
              f"  rollout success {row['rollout_success']}  {row['env_steps_per_s']:.1f} steps/s"
              f"  {row['updates_per_s']:.1f} upd/s", flush=True)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--episodes", type=int, default=2000, help="episode budget (T = 50 steps each)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--eval-every-episodes", type=int, default=100, help="0: only the final eval")
    p.add_argument("--eval-episodes", type=int, default=100)
    p.add_argument("--eval-seed", type=int, default=None, help="seed of the eval episodes; default seed + 10000")
    p.add_argument("--threads", type=int, default=None, help="torch.set_num_threads; default: torch's")
    p.add_argument("--budget-s", type=float, default=None, help="wall-clock cap from learn() start, eval included")
    p.add_argument("--gradient-steps-per-episode", type=int, default=None,
                   help="train_freq=(1, 'episode') with this many gradient steps (ours: 20); default 1 per env step")
    p.add_argument("--out", type=Path, default=Path("runs/sb3_peer"))
    args = p.parse_args()
    if args.episodes <= 0 or args.eval_episodes <= 0 or args.eval_every_episodes < 0:
        p.error("--episodes and --eval-episodes must be positive, --eval-every-episodes non-negative")
    if args.threads is not None:
        torch.set_num_threads(args.threads)
    args.out.mkdir(parents=True, exist_ok=True)
    eval_seed = args.seed + 10_000 if args.eval_seed is None else args.eval_seed

    env = GoalEnvAdapter(TASK, seed=args.seed)
    eval_env = GoalEnvAdapter(TASK, seed=eval_seed)
    T = env.horizon
    if args.gradient_steps_per_episode is None:
        schedule = dict(train_freq=1, gradient_steps=1)
    else:
        schedule = dict(train_freq=(1, "episode"), gradient_steps=args.gradient_steps_per_episode)
    config = dict(policy="MultiInputPolicy", replay_buffer_class="HerReplayBuffer",
                  replay_buffer_kwargs=dict(goal_selection_strategy="future", n_sampled_goal=4),
                  buffer_size=min(1_000_000, args.episodes * T), batch_size=256, learning_rate=1e-3, gamma=0.98,
                  tau=0.05, learning_starts=1000, policy_kwargs=dict(net_arch=[256, 256, 256]),
                  action_noise_sigma=0.2, **schedule)
    kwargs = {k: v for k, v in config.items() if k not in ("policy", "replay_buffer_class", "action_noise_sigma")}
    model = sb3.DDPG(config["policy"], env, replay_buffer_class=sb3.HerReplayBuffer,
                     action_noise=NormalActionNoise(np.zeros(4), config["action_noise_sigma"] * np.ones(4)),
                     seed=args.seed, device="cpu", verbose=0, **kwargs)
    cb = Checkpoints(args, eval_env, eval_seed, args.out / "progress.csv")
    print(f"sb3 {sb3.__version__} DDPG+HER on our {TASK}: {args.episodes} episodes x {T} steps, seed {args.seed}, "
          f"torch threads {torch.get_num_threads()}, schedule {schedule}, budget {args.budget_s} s", flush=True)
    model.learn(total_timesteps=args.episodes * T, callback=cb)
    wall = time.perf_counter() - cb.t0
    train = wall - cb.eval_s
    last = cb.rows[-1]
    figures = {
        "benchmark": "sb3_peer", "task": TASK, "algo": "DDPG+HER", "seed": args.seed,
        "episodes": cb.episodes, "env_steps": model.num_timesteps, "updates": model._n_updates,
        "wall_clock_s": round(wall, 2), "train_wall_clock_s": round(train, 2), "eval_wall_clock_s": round(cb.eval_s, 2),
        "final_success": last["eval_success"], "final_return": last["eval_return"],
        "best_success": max(r["eval_success"] for r in cb.rows), "rollout_success": last["rollout_success"],
        "env_steps_per_s": round(model.num_timesteps / train, 2), "updates_per_s": round(model._n_updates / train, 2),
        "eval_episodes": args.eval_episodes, "eval_every_episodes": args.eval_every_episodes, "eval_seed": eval_seed,
        "stopped_by": cb.stopped_by, "budget_s": args.budget_s, "torch_threads": torch.get_num_threads(),
        "config": {k: (list(v) if isinstance(v, tuple) else v) for k, v in config.items()},
        "sb3_version": sb3.__version__, "torch_version": torch.__version__, "mujoco_version": mujoco.__version__,
        "gymnasium_version": gymnasium.__version__, "cpu_count": os.cpu_count(), "machine": machine(),
        "out": str(args.out),
    }
    (args.out / "summary.json").write_text(json.dumps(figures, indent=1, sort_keys=True) + "\n")
    env.close()
    eval_env.close()
    emit(figures)


if __name__ == "__main__":
    main()
