"""Which of a run's checkpoints does its reward prefer, and which does each checkpoint's critic prefer?

For each checkpoint tag (``best``, ``latest``, or a folder name such as ``latest-000170``), ``episodes``
deterministic test episodes on the same seeds (the Fig. 9 test envs, the run's config: its boxes, state extension
and reward with the method's full eta), and for each: test success, the **discounted return** of the env's reward
(what the critic should estimate at the first step), MuJoCo contact and ``collision``-flag steps, and how far the
puck moved. Then, for every pair, the critic of checkpoint B at the episodes' first states with the actions of
checkpoint A's policy: a critic that ranks A's first action above its own policy's while A's true return is
higher points at the actor (a local optimum), one that ranks its own higher where the return says otherwise at the
critic. Prints a table, then one JSON line::

    python recipes/compare_checkpoints.py runs/FetchSlideObstacle/bbox_hgg_eta-2_hold/seed0 best latest [--episodes 100]
"""
from __future__ import annotations

import argparse
import json
import os
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("LP_NUM_THREADS", "0")

import torch  # noqa: E402

from bbhgg.train.builder import restore_run  # noqa: E402
from bbhgg.train.evaluate import deterministic_rollout, episode_metrics  # noqa: E402


def discounted_return(reward: torch.Tensor, gamma: float) -> torch.Tensor:
    """``sum_t gamma^t r_t`` over the last dim of ``reward`` ([episodes, T])."""
    return (reward * gamma ** torch.arange(reward.shape[-1], dtype=reward.dtype)).sum(-1)


def compare(run_dir: Path, tags: list[str], episodes: int = 100, seed: int = 20261213) -> dict:
    agents, rows = {}, {}
    for tag in tags:                                                  # the same seed: the same episodes for every tag
        run = restore_run(run_dir, tag, episodes, seed)
        cfg, agent = run.cfg, run.agent
        td = deterministic_rollout(run.env, agent.policy)
        run.env.close()
        ret = discounted_return(td["next", "reward"][..., 0], cfg.gamma)
        moved = (td["achieved_goal"][:, -1] - td["achieved_goal"][:, 0]).norm(dim=-1)
        agents[tag] = agent
        rows[tag] = {"checkpoint": run.folder.name, "cycle": run.state["counters"]["cycle"],
                     **episode_metrics(td, tolerances=()),
                     "return": ret.mean().item(), "return_std": ret.std().item(),
                     "puck_moved_m": moved.mean().item(), "puck_moved_5cm": (moved > 0.05).float().mean().item(),
                     "first": td[:, 0].exclude("next")}
    for b, critic_of in agents.items():                               # Q_B(s0, pi_A(s0)) for every A
        q = {}
        for a, row in rows.items():
            with torch.no_grad():
                x = critic_of.normalizer(row["first"].clone())        # A's first states and A's first actions
                q[a] = critic_of.critic(x)["state_action_value"].mean().item()
        rows[b]["critic_q0"] = q
    for row in rows.values():
        row.pop("first")
    return {"run": str(run_dir), "task": cfg.task.name, "eta": cfg.method.eta, "gamma": cfg.gamma,
            "episodes": episodes, "seed": seed, "checkpoints": rows}


def main(argv: list[str] | None = None) -> dict:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("run_dir", type=Path)
    p.add_argument("tags", nargs="*", default=["best", "latest"])
    p.add_argument("--episodes", type=int, default=100)
    p.add_argument("--seed", type=int, default=20261213)
    p.add_argument("--threads", type=int, default=1)
    args = p.parse_args(argv)
    torch.set_num_threads(args.threads)
    try:                                    # refused if made with other encoder or index files than these
        out = compare(args.run_dir, args.tags, args.episodes, args.seed)
    except ValueError as e:
        raise SystemExit(str(e)) from None
    rows = out["checkpoints"]
    print(f"{out['task']} eta {out['eta']}, {out['episodes']} episodes, seed {out['seed']}")
    print("| checkpoint (cycle) | success | discounted return (std) | contact / collision steps | puck moved (> 5 cm) | "
          + " | ".join(f"critic {t}: Q(s0, a0)" for t in rows) + " |")
    print("|---" * (5 + len(rows)) + "|")
    for t, r in rows.items():
        qs = " | ".join(f"{rows[c]['critic_q0'][t]:.2f}" for c in rows)
        print(f"| {t} ({r['cycle']}) | {r['success']:.2f} | {r['return']:.2f} ({r['return_std']:.2f}) | "
              f"{r['contact_steps']:.2f} / {r['collision_steps']:.2f} | {r['puck_moved_m']:.3f} m "
              f"({r['puck_moved_5cm']:.2f}) | {qs} |")
    print(json.dumps(out))
    return out


if __name__ == "__main__":
    main()
