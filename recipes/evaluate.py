"""Evaluate a run's checkpoint, or an exported policy, with the paper's Fig. 9 protocol (paper Sec. VI-B;
docs/design.md).

``episodes`` deterministic test episodes; an episode succeeds if the puck ends within the threshold of the goal
and had at most N steps with a puck-obstacle MuJoCo contact, for each N in ``tolerances``; then how the episodes
end (``outcomes``: clean and touched successes, and the failures split into untouched, wrong goal region, short of
halfway, overshot and missed; success per goal region), and where the contact steps of the touched episodes happen
(``contacts``: ``bbhgg.train.contacts.contact_geometry``, from the simulator's boxes). Prints a table and, last,
one JSON line (``success``, ``success_N0/2/4``, ``episodes``, ``eval_seed``, ``task``, ``source``); a run folder's
evaluation is also written to ``<run_dir>/eval-<tag>.json``. ``actor``: ``tested`` (the actor the checkpoint's
test measured: the average of the actor for ``tag=best_average``), ``live`` or ``average`` (a run that kept an
average of the actor, ``average_cycles`` > 0; written to ``eval-<tag>-<actor>.json``).

    python recipes/evaluate.py run_dir=runs/FetchMovingObstacle/real/seed0 [tag=best] [episodes=100]
    python recipes/evaluate.py task=FetchMovingObstacle policy=shipped episodes=100 eval_seed=20261213
    python recipes/evaluate.py policy=exports/my_agent episodes=20 video=episodes.gif [video_episodes=3]

``policy=shipped`` is the agent shipped in ``bbhgg/agents/<task>/``; ``policy=<folder>`` a folder written by
``recipes/export_policy.py`` (``bbhgg.train.shipped``). ``eval_seed`` is the test episodes' seed in either mode
(``seed`` is its older name; give one of them). ``video=<file>`` (``.gif``, or ``.mp4`` with imageio-ffmpeg)
records the first ``video_episodes`` test episodes (``bbhgg.train.video``).
"""
from __future__ import annotations

import json
import os
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("LP_NUM_THREADS", "0")

import hydra  # noqa: E402
from omegaconf import DictConfig, OmegaConf  # noqa: E402

from bbhgg.envs import get_task, task_names  # noqa: E402
from bbhgg.train.contacts import contact_geometry, keep_simulator_boxes  # noqa: E402
from bbhgg.train.evaluate import deterministic_rollout, episode_metrics, episode_outcomes  # noqa: E402
from bbhgg.train.builder import ACTORS, restore_run  # noqa: E402
from bbhgg.train.checkpoint import CheckpointError  # noqa: E402

DEFAULT_SEED = 20261213      # the test episodes differ from the training and the training-test ones


def _int(ecfg: DictConfig, name: str, low: int):
    value = ecfg.get(name)
    if not isinstance(value, int) or isinstance(value, bool) or value < low:
        what = {0: "a non-negative int", 1: "a positive int"}.get(low, f"an int >= {low}")
        raise SystemExit(f"{name} must be {what}, got {value!r}")
    return value


def _eval_seed(ecfg: DictConfig) -> int:
    """``eval_seed``, or ``seed`` (its older name), or the default; both given and different: refused."""
    given = {k: ecfg.get(k) for k in ("eval_seed", "seed") if ecfg.get(k) is not None}
    for k in given:
        _int(ecfg, k, 0)
    if len(set(given.values())) > 1:
        raise SystemExit(f"eval_seed={given['eval_seed']} and seed={given['seed']} disagree: give one of them "
                         f"(seed is eval_seed's older name)")
    return next(iter(given.values()), DEFAULT_SEED)


def _one_line(e: Exception) -> str:
    return "; ".join(line.strip() for line in str(e).splitlines() if line.strip())


def _from_run(ecfg: DictConfig, episodes: int, seed: int) -> dict:
    run_dir = Path(hydra.utils.to_absolute_path(ecfg.run_dir))
    if not run_dir.is_dir():
        raise SystemExit(f"no run folder {run_dir}")
    try:                                    # refused if made with other encoder or index files than these
        run = restore_run(run_dir, str(ecfg.tag), episodes, seed, actor=str(ecfg.get("actor", "tested")))
    except (ValueError, CheckpointError) as e:
        raise SystemExit(f"cannot evaluate {run_dir}: " + _one_line(e)) from None
    cycle = run.state["counters"]["cycle"]
    which = "" if run.actor == "live" else f", the {run.actor} actor"
    return {"cfg": run.cfg, "env": run.env, "policy": run.agent.policy, "run_dir": run_dir, "actor": run.actor,
            "checkpoint": run.folder.name, "cycle": cycle,
            "source": f"{run_dir} {run.folder.name} (cycle {cycle}{which})"}


def _from_export(ecfg: DictConfig, episodes: int, seed: int) -> dict:
    from bbhgg.train.shipped import PolicyError, load_policy, shipped_agent_dir

    name, task = str(ecfg.policy), ecfg.get("task")
    if isinstance(task, DictConfig):        # task=<Task> on the command line selects the task's config group
        task = task.get("name")
    if task is not None and task not in task_names():
        raise SystemExit(f"unknown task {task!r}; one of {', '.join(task_names())}")
    if name == "shipped":
        if task is None:
            raise SystemExit("policy=shipped needs task=<Task> (one of " + ", ".join(task_names()) + ")")
        folder = shipped_agent_dir(task)
        if not folder.exists():
            raise SystemExit(f"no agent is shipped for {task} yet (bbhgg/agents/{task} does not exist): export one "
                             f"with recipes/export_policy.py and give policy=<its folder>")
    else:
        folder = Path(hydra.utils.to_absolute_path(name))
    try:
        shipped = load_policy(folder)
        if task is not None and shipped.cfg.task.name != task:
            raise SystemExit(f"{folder} is a {shipped.cfg.task.name} policy, not {task}'s")
        env = shipped.make_env(episodes, seed)
        policy = shipped.make_policy(env)
    except (PolicyError, ValueError, FileNotFoundError) as e:
        raise SystemExit(f"cannot evaluate {folder}: " + _one_line(e)) from None
    src = shipped.info["source"]
    return {"cfg": shipped.cfg, "env": env, "policy": policy, "run_dir": None, "checkpoint": src["checkpoint"],
            "cycle": src["cycle"], "source": f"{folder}: {shipped.source}"}


@hydra.main(config_path="conf", config_name="evaluate", version_base="1.3")
def main(ecfg: DictConfig) -> dict:
    # every bad input is one line and a non-zero exit; a run folder is only read (a trainer may be running in it:
    # its checkpoints are whole folders behind an atomically replaced pointer, so no lock is needed to read one)
    episodes = _int(ecfg, "episodes", 1)
    seed = _eval_seed(ecfg)
    if not (OmegaConf.is_list(ecfg.tolerances)
            and all(isinstance(n, int) and not isinstance(n, bool) and n >= 0 for n in ecfg.tolerances)):
        raise SystemExit(f"tolerances must be a list of non-negative ints, got {ecfg.tolerances}")
    video = ecfg.get("video")
    if video is not None:
        _int(ecfg, "video_episodes", 1)
        if _int(ecfg, "video_size", 16) > 1024:           # the scene's offscreen buffer (bbhgg/envs/scene.py)
            raise SystemExit(f"video_size must be at most 1024, got {ecfg.video_size}")
        if Path(str(video)).suffix.lower() not in (".gif", ".mp4"):
            raise SystemExit(f"video must name a .gif or an .mp4 file, got {video!r}")
        if Path(str(video)).suffix.lower() == ".mp4":
            try:
                import imageio  # noqa: F401
                import imageio_ffmpeg  # noqa: F401
            except ImportError:
                raise SystemExit(f"video={video}: an .mp4 needs imageio and imageio-ffmpeg (pip install imageio "
                                 f"imageio-ffmpeg), which are not installed; give video=<file>.gif") from None
    actor = ecfg.get("actor", "tested")
    if actor not in ACTORS:
        raise SystemExit(f"actor must be one of {', '.join(ACTORS)}, got {actor!r}")
    if ecfg.get("policy") is not None and ecfg.get("run_dir") is not None:
        raise SystemExit("give either run_dir=<run folder> or policy=<export folder | shipped>, not both")
    if ecfg.get("policy") is not None:
        got = _from_export(ecfg, episodes, seed)
    elif ecfg.get("run_dir") is not None:
        got = _from_run(ecfg, episodes, seed)
    else:
        raise SystemExit("nothing to evaluate: give run_dir=<run folder>, policy=<export folder>, or "
                         "task=<Task> policy=shipped")
    cfg, run_dir = got["cfg"], got["run_dir"]
    task = get_task(cfg.task.name)
    env = keep_simulator_boxes(got["env"]) if task.n_obstacles else got["env"]  # the encoder's boxes still go to the agent
    policy, recorder = got["policy"], None
    if video is not None:
        from bbhgg.train.video import EpisodeRecorder

        policy = recorder = EpisodeRecorder(env, got["policy"], min(ecfg.video_episodes, episodes))
    td = deterministic_rollout(env, policy)
    video_path = None
    if recorder is not None:
        from bbhgg.train.video import VideoError, render_episodes, write_video

        t0 = time.perf_counter()
        recorder.finish()
        frames = render_episodes(env, td, recorder, size=ecfg.video_size)
        video_path = Path(hydra.utils.to_absolute_path(str(video)))
        try:
            video_path.parent.mkdir(parents=True, exist_ok=True)
            write_video(video_path, frames, fps=1.0 / env.base_env.control_dt)
        except (VideoError, OSError) as e:
            got["env"].close()
            raise SystemExit(_one_line(e)) from None
        print(f"video: {len(recorder.rows)} episodes, {len(frames)} frames -> {video_path} "
              f"({time.perf_counter() - t0:.1f} s)")
    result = episode_metrics(td, tolerances=tuple(ecfg.tolerances))
    outcomes = episode_outcomes(td, task.goal_centres)
    contacts = contact_geometry(td, task) if task.n_obstacles else None
    got["env"].close()                      # its renderer and simulations, as compare_checkpoints.py does
    out = {"task": cfg.task.name, "method": cfg.method.name, "seed": cfg.seed, "checkpoint": got["checkpoint"],
           "actor": got.get("actor", "live"), "cycle": got["cycle"], "episodes": episodes, "eval_seed": seed, **result,
           "outcomes": outcomes, "contacts": contacts}
    if run_dir is not None:
        # eval-<tag>.json (the actor its checkpoint tested), eval-<tag>-<actor>.json for another actor; whole or
        # not at all: written aside, then renamed over
        target = run_dir / (f"eval-{ecfg.tag}.json" if actor == "tested" else f"eval-{ecfg.tag}-{actor}.json")
        tmp = target.with_name(f".{target.name}.tmp-{os.getpid()}")
        tmp.write_text(json.dumps(out, indent=2))
        os.replace(tmp, target)
    print(f"{cfg.task.name} {cfg.method.name} seed {cfg.seed} ({got['checkpoint']}, cycle {got['cycle']}), "
          f"{episodes} episodes" + ("" if run_dir is not None else f", eval_seed {seed}, policy {got['source']}"))
    print("| N | success |\n|---|---|")
    for n in ecfg.tolerances:
        print(f"| {n} | {result[f'success_N{n}']:.2f} |")
    print(f"| no collision criterion | {result['success']:.2f} |  (mean contact steps {result['contact_steps']:.1f})")
    fmt = lambda d: ", ".join(f"{k} {'-' if v is None else f'{v:.2f}'}" for k, v in d.items())  # noqa: E731
    print("outcomes: " + fmt(outcomes))
    for name, figures in (contacts or {}).items():
        print(f"contacts, {name.replace('_', ' ')}: " + fmt(figures))
    summary = {"task": cfg.task.name, "method": cfg.method.name, "source": got["source"], "episodes": episodes,
               "eval_seed": seed, **{k: result[k] for k in ("success", *(f"success_N{n}" for n in ecfg.tolerances))},
               "contact_steps": result["contact_steps"], "video": None if video_path is None else str(video_path)}
    print(json.dumps(summary))
    return out


if __name__ == "__main__":
    main()
