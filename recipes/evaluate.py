"""Evaluate a run's checkpoint with the paper's Fig. 9 protocol (paper Sec. VI-B; docs/design.md).

``episodes`` deterministic test episodes; an episode succeeds if the puck ends within the threshold of the goal
and had at most N steps with a puck-obstacle MuJoCo contact, for each N in ``tolerances``; then how the episodes
end (``outcomes``: clean and touched successes, and the failures split into untouched, wrong goal region, short of
halfway, overshot and missed; success per goal region), and where the contact steps of the touched episodes happen
(``contacts``: ``bbhgg.train.contacts.contact_geometry``, from the simulator's boxes). Prints a table and writes
``<run_dir>/eval-<tag>.json``.

    python recipes/evaluate.py run_dir=runs/FetchMovingObstacle/real/seed0 [tag=best] [episodes=100]
"""
from __future__ import annotations

import json
import os
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("LP_NUM_THREADS", "0")

import hydra  # noqa: E402
from omegaconf import DictConfig, OmegaConf  # noqa: E402

from bbhgg.envs import get_task  # noqa: E402
from bbhgg.train.contacts import contact_geometry, keep_simulator_boxes  # noqa: E402
from bbhgg.train.evaluate import deterministic_rollout, episode_metrics, episode_outcomes  # noqa: E402
from bbhgg.train.builder import restore_run  # noqa: E402
from bbhgg.train.checkpoint import CheckpointError  # noqa: E402


@hydra.main(config_path="conf", config_name="evaluate", version_base="1.3")
def main(ecfg: DictConfig) -> dict:
    run_dir = Path(hydra.utils.to_absolute_path(ecfg.run_dir))
    # every bad input is one line and a non-zero exit; a run folder is only read (a trainer may be running in it:
    # its checkpoints are whole folders behind an atomically replaced pointer, so no lock is needed to read one)
    for name in ("episodes", "seed"):
        value = ecfg[name]
        if not isinstance(value, int) or isinstance(value, bool) or value < (1 if name == "episodes" else 0):
            raise SystemExit(f"{name} must be {'a positive' if name == 'episodes' else 'a non-negative'} int, "
                             f"got {value!r}")
    if not (OmegaConf.is_list(ecfg.tolerances)
            and all(isinstance(n, int) and not isinstance(n, bool) and n >= 0 for n in ecfg.tolerances)):
        raise SystemExit(f"tolerances must be a list of non-negative ints, got {ecfg.tolerances}")
    if not run_dir.is_dir():
        raise SystemExit(f"no run folder {run_dir}")
    try:                                    # refused if made with other encoder or index files than these
        run = restore_run(run_dir, str(ecfg.tag), ecfg.episodes, ecfg.seed)
    except (ValueError, CheckpointError) as e:
        lines = [line.strip() for line in str(e).splitlines() if line.strip()]
        raise SystemExit(f"cannot evaluate {run_dir}: " + "; ".join(lines)) from None
    cfg, state, folder = run.cfg, run.state, run.folder
    task = get_task(cfg.task.name)
    env = keep_simulator_boxes(run.env) if task.n_obstacles else run.env    # the encoder's boxes still go to the agent
    td = deterministic_rollout(env, run.agent.policy)
    result = episode_metrics(td, tolerances=tuple(ecfg.tolerances))
    outcomes = episode_outcomes(td, task.goal_centres)
    contacts = contact_geometry(td, task) if task.n_obstacles else None
    run.env.close()                         # its renderer and simulations, as compare_checkpoints.py does
    out = {"task": cfg.task.name, "method": cfg.method.name, "seed": cfg.seed, "checkpoint": folder.name,
           "cycle": state["counters"]["cycle"], "episodes": ecfg.episodes, "eval_seed": ecfg.seed, **result,
           "outcomes": outcomes, "contacts": contacts}
    target = run_dir / f"eval-{ecfg.tag}.json"   # whole or not at all: written aside, then renamed over
    tmp = target.with_name(f".{target.name}.tmp-{os.getpid()}")
    tmp.write_text(json.dumps(out, indent=2))
    os.replace(tmp, target)
    print(f"{cfg.task.name} {cfg.method.name} seed {cfg.seed} ({folder.name}, cycle {out['cycle']}), "
          f"{ecfg.episodes} episodes")
    print("| N | success |\n|---|---|")
    for n in ecfg.tolerances:
        print(f"| {n} | {result[f'success_N{n}']:.2f} |")
    print(f"| no collision criterion | {result['success']:.2f} |  (mean contact steps {result['contact_steps']:.1f})")
    fmt = lambda d: ", ".join(f"{k} {'-' if v is None else f'{v:.2f}'}" for k, v in d.items())  # noqa: E731
    print("outcomes: " + fmt(outcomes))
    for name, figures in (contacts or {}).items():
        print(f"contacts, {name.replace('_', ' ')}: " + fmt(figures))
    return out


if __name__ == "__main__":
    main()
