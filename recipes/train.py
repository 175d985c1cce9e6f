"""Train and evaluate HER / HGG / G-HGG / Real on a task, HGG-paper style (paper Sec. III-C to V-D). Reads top to bottom.

    python recipes/train.py benchmark=FetchMovingObstacle seed=0     # one named config per result (conf/benchmark)
    python recipes/train.py task=FetchPush method=hgg experiment=small # a few minutes
    python recipes/train.py ... seed=3 task.epochs=5 run_dir=runs/x   # any field of bbhgg.train.config's dataclasses

Per cycle: reset the envs (HGG matches one exploration goal per env), roll out one episode in each with
exploration, store the episodes, update the normaliser and the trajectory pool, then ``updates_per_episode``
DDPG updates per episode with a soft target update after each group, then test ``eval_episodes`` deterministic
episodes. Logs go through TorchRL's CSV logger to ``<run_dir>/``; ``<run_dir>/latest`` and ``best`` point at
atomic checkpoints (``best``: the best per-cycle test of the whole run; ``reached``: the first tested policy at the
paper's line of the task); rerunning the same command resumes after a kill.
"""
from __future__ import annotations

import copy
import functools
import json
import os
import random
import sys
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("LP_NUM_THREADS", "0")

import hydra  # noqa: E402
import numpy as np  # noqa: E402
import torch  # noqa: E402
from omegaconf import DictConfig  # noqa: E402
from tensordict.nn import TensorDictSequential  # noqa: E402
from torchrl.collectors import MultiSyncCollector  # noqa: E402
from torchrl.envs import TransformedEnv  # noqa: E402
from torchrl.envs.utils import RandomPolicy  # noqa: E402
from torchrl.modules import AdditiveGaussianModule, EGreedyModule  # noqa: E402

from bbhgg.graph import UNREACHABLE  # noqa: E402
from bbhgg.modules import PolicyOnDevice  # noqa: E402
from bbhgg.hgg import HGGSampler, TrajectoryPool  # noqa: E402
from bbhgg.replay import HindsightReplayBuffer  # noqa: E402
from bbhgg.train import AsyncTester, CheckpointError, evaluate, load_checkpoint, parse_config, save_checkpoint  # noqa: E402
from bbhgg.train.checkpoint import MANIFEST, list_checkpoints  # noqa: E402
from bbhgg.train.config import fingerprints_match, register_configs, resolve_device  # noqa: E402
from bbhgg.train.builder import (WorkerEnvFactory, check_perception_digest, make_agent, make_distance,  # noqa: E402
                                 make_task_env, perception_digest, policy_keys, reward_fn)
from bbhgg.train.loggers import make_logger  # noqa: E402
from bbhgg.train.paper import meets_line, reach_line  # noqa: E402
from bbhgg.train.learner import LEARNERS  # noqa: E402
from bbhgg.train.schedules import PenaltySchedule  # noqa: E402
from bbhgg.train.update import sync_module  # noqa: E402
from bbhgg.train.provenance import record_start  # noqa: E402
from bbhgg.train.run_folder import RunFolder, RunFolderError  # noqa: E402
from bbhgg.transforms import AssignmentTable, CollisionPenaltyReward, HGGGoalTransform  # noqa: E402


class TargetRNG:
    """The generator of the target pairs drawn in this process, checkpointed like the envs' (``rng``)."""

    def __init__(self, rng: np.random.Generator) -> None:
        self._rng = rng

    @property
    def rng(self) -> np.random.Generator:
        return self._rng


def seed_everything(seed: int) -> None:
    random.seed(seed)
    np.random.seed(seed)
    torch.manual_seed(seed)


def rng_state(envs) -> dict:
    return {"torch": torch.get_rng_state(), "numpy": np.random.get_state()[1].tolist(), "python": random.getstate()[1],
            "envs": [json.dumps(e.rng.bit_generator.state) for e in envs]}


def set_rng_state(state: dict, envs) -> None:
    torch.set_rng_state(state["torch"])
    np.random.set_state(("MT19937", np.asarray(state["numpy"], dtype=np.uint32), 624, 0, 0.0))
    random.setstate((3, tuple(state["python"]), None))
    for e, s in zip(envs, state["envs"]):
        e.rng.bit_generator.state = json.loads(s)


def _test_metrics(test: dict) -> dict:
    """The per-cycle test's figures: success (no criterion, and N = 0, 2, 4), MuJoCo contact steps, steps the
    method's ``collision`` flag was on (the encoder's boxes for Bbox-HGG), final distance, and how the episodes
    ended (``test/outcome_<name>``, ``bbhgg.train.evaluate.episode_outcomes``; an empty one is not logged)."""
    return {"test/success": test["success"], **{f"test/success_N{k}": test[f"success_N{k}"] for k in (0, 2, 4)},
            "test/contact_steps": test["contact_steps"], "test/collision_steps": test["collision_steps"],
            "test/final_distance": test["final_distance"],
            **{f"test/{k}": v for k, v in test.items() if k.startswith("outcome_") and v is not None}}


def _tested_state(state: dict, result: dict, payload: dict | None, **counters: float) -> dict:
    """What a checkpoint of a tested policy holds: this cycle's ``state`` (a test between cycles: its weights),
    else the worker test's ``payload`` (the weights it tested), its counters updated with ``counters``."""
    if payload is None:
        return {k: v for k, v in state.items() if k not in ("rng", "tests")}
    return {**payload, "counters": {**payload["counters"], **counters}, "test": result}


register_configs()   # the dataclasses: the schema and the defaults of recipes/conf/train.yaml


@hydra.main(config_path="conf", config_name="train", version_base="1.3")
def main(dcfg: DictConfig) -> float:
    try:                                    # every field by type and range, before anything is written
        cfg = parse_config(dcfg)
        device = resolve_device(cfg.device)  # the learner's, the encoder's and the acting policy's; MuJoCo, the renderer
                                             # and the env outputs stay on the CPU
    except ValueError as e:                 # one line naming the field, exit status 2, no run folder made
        print(e, file=sys.stderr, flush=True)
        raise SystemExit(2) from None
    # the run folder: locked for this process before anything is written there (a second trainer is refused with
    # a line naming this one); resume=false into a folder holding a run is refused unless overwrite=true moves it
    run_folder = RunFolder(hydra.utils.to_absolute_path(cfg.run_dir))
    try:
        resuming = run_folder.lock().prepare(cfg.resume, cfg.overwrite)
    except RunFolderError as e:
        raise SystemExit(str(e)) from None
    run_dir = run_folder.path
    torch.set_num_threads(cfg.threads)
    seed_everything(cfg.seed)
    method, epochs = cfg.method, cfg.task.epochs

    # --- envs: training envs (one per episode of a cycle) with HGG's goals at reset; separate test envs ------
    pool = TrajectoryPool(method.hgg_pool)
    sampler = HGGSampler(pool, lambda td: agent.loss.value(agent.normalizer.normalize(td.to(device))).squeeze(-1).cpu(),
                         c=method.hgg_c, noise=method.hgg_noise, stop_threshold=method.hgg_stop,
                         generator=torch.Generator().manual_seed(cfg.seed))
    hgg_goals = HGGGoalTransform(sampler, enabled=method.hgg)
    env = make_task_env(cfg, cfg.episodes, cfg.seed, extra=[hgg_goals], device=device)
    # the tests: here between cycles, or (eval_async) in a worker process while the next cycle trains; the
    # generator list of the checkpoints keeps the same shape either way
    tester = AsyncTester(cfg, cfg.eval_episodes, cfg.seed + 10_000) if cfg.eval_async else None
    eval_env = None if tester else make_task_env(cfg, cfg.eval_episodes, cfg.seed + 10_000, device=device)
    eval_rng = TargetRNG(np.random.default_rng(cfg.seed + 10_000)) if tester else eval_env.base_env
    base_env = env.base_env
    task, horizon = base_env.task, base_env.horizon
    sampler.distance_threshold = task.distance_threshold

    # --- networks, normaliser, loss, target updates, optimisers, exploration -------------------------------
    agent = make_agent(cfg, env)
    agent.loss.to(device)                   # actor, critic, their targets and the normaliser
    loss, normalizer = agent.loss, agent.normalizer
    # the policy that acts in the envs: the learner's own on the CPU, else a CPU copy synced after every cycle
    if device.type == "cpu":
        policy = agent.policy
    elif cfg.collector_workers > 1:          # workers act with a CPU copy, synced after every cycle
        policy = copy.deepcopy(agent.policy).to("cpu")
    else:                                    # the learner's own modules on the GPU, actions back on the CPU
        policy = PolicyOnDevice(agent.policy, device)
    learner = LEARNERS[cfg.learner.name](loss, cfg.learner)   # its optimisers and soft target update (ddpg | td3)
    act_spec = env.action_spec_unbatched    # per env, so the same modules act in envs of any batch size
    explore = TensorDictSequential(
        policy,
        AdditiveGaussianModule(act_spec, sigma_init=cfg.explore_sigma, sigma_end=cfg.explore_sigma),
        EGreedyModule(act_spec, eps_init=cfg.explore_eps, eps_end=cfg.explore_eps),
    )
    random_policy = RandomPolicy(env.action_spec)

    # --- HGG's distance (Euclidean, or a graph from the method's obstacle source) and value scale ----------
    sampler.distance = make_distance(cfg, env, seed=cfg.seed)
    sampler.value_range = (loss.q_min, loss.q_max)
    # the authors' scaling: max_dis over 1000 target pairs of the task
    pairs = [base_env.reset() for _ in range(max(1, 1000 // cfg.episodes))]
    d = torch.cat([torch.as_tensor(sampler.distance(p["achieved_goal"].double(), p["desired_goal"].double()))
                   for p in pairs])
    max_dis = float(d[d < UNREACHABLE].max()) if (d < UNREACHABLE).any() else 1.0
    sampler.value_weight = HGGSampler.default_value_weight(max_dis, gamma=cfg.gamma, lipschitz=method.hgg_lipschitz)
    init_keys = [k for k in policy_keys(cfg) if k != "desired_goal"]   # s_0 of the pool's trajectories
    target_rng = TargetRNG(np.random.default_rng([cfg.seed, 7]))     # target pairs drawn here (collector_workers > 1)

    # --- replay: whole episodes, HER "future" on ag_{t+1..T}, energy-based prioritisation -------------------
    schedule = PenaltySchedule.from_method(method)   # eta per cycle (eq. 14 with a warm-up and a ramp)
    stored = sorted(set(policy_keys(cfg)) | {"achieved_goal", "action", "collision"})
    rb = HindsightReplayBuffer(reward_fn(cfg, task.distance_threshold), horizon=horizon,
                               capacity_episodes=cfg.buffer_episodes, energy=cfg.energy,
                               her_ratio=cfg.her_ratio, batch_size=cfg.batch_size, device=device,
                               recompute="all" if schedule.is_scheduled else "relabelled")
    # the collision penalty's holders (the env's reward transform, HER's reward callable): an eta warm-up
    # runs the first cycles with eta = -1 and switches them to method.eta after, in a step or a ramp
    # (the PenaltySchedule; every sampled reward follows).
    # Collector workers keep their own reward transforms at method.eta; with a warm-up HER recomputes every
    # sampled reward here, so what the workers stored is never learned from.
    her_penalty = getattr(rb.reward_fn, "__self__", None)
    penalties = [t for t in env.transform.modules() if isinstance(t, CollisionPenaltyReward)]
    penalties += [her_penalty] if isinstance(her_penalty, CollisionPenaltyReward) else []

    # --- resume --------------------------------------------------------------------------------------------
    counters = {"cycle": 0, "env_steps": 0, "updates": 0, "episodes": 0, "best_success": -1.0, "wall_clock": 0.0,
                "cpu_time": 0.0, "hgg_stopped_at": None, "reached_at": None}   # reached: the first test at the line
    digest = perception_digest(cfg)
    if resuming or cfg.fork_from:
        source = run_dir if resuming else Path(hydra.utils.to_absolute_path(cfg.fork_from))
        one_folder = not resuming and (source / MANIFEST).exists()      # a fork from one checkpoint folder
        try:                                                            # (else a run folder's latest)
            state, folder = load_checkpoint(source.parent, source.name) if one_folder else load_checkpoint(source)
        except CheckpointError as e:
            raise SystemExit(f"cannot {'resume' if resuming else 'fork'} {source}: {e}") from None
        if resuming and not fingerprints_match(state["config"], cfg.fingerprint()):
            raise SystemExit(f"{run_dir} holds a checkpoint of another config; use another run_dir or resume=false.\n"
                             f"checkpoint: {state['config']}\nthis run:   {cfg.fingerprint()}")
        if not resuming and state["config"]["task"]["name"] != cfg.task.name:
            raise SystemExit(f"cannot fork {folder}: it is a {state['config']['task']['name']} run, this is {cfg.task.name}")
        try:                                # the encoder and index files by content, not only by path
            check_perception_digest(state.get("perception"), digest, run_dir)
        except ValueError as e:
            raise SystemExit(str(e)) from None
        learner.load_state_dict(state)      # the loss, both optimisers and the learner's counters
        if policy is not agent.policy and not isinstance(policy, PolicyOnDevice):
            sync_module(agent.policy, policy)
        sampler.load_state_dict(state["sampler"])
        sampler.value_weight = state["value_weight"]
        counters.update(state["counters"])
        if not resuming:                    # a fork: its own best among its own tests, none of the source's queued
            counters["best_success"] = -1.0
            counters["reached_at"] = None
            state["tests"] = None
        if method.hgg and not sampler.active and counters["hgg_stopped_at"] is None:   # a checkpoint from before
            counters["hgg_stopped_at"] = counters["cycle"] - 1                        # the counter: stopped by now
        set_rng_state(state["rng"], [base_env, eval_rng, target_rng])
        if tester is not None and state.get("tests"):
            tester.load_state_dict(state["tests"])           # the tests still queued at the checkpoint, again
        if (folder / "replay").exists():    # no pickle; load_checkpoint checked every file against the manifest
            try:
                rb.load_from(folder / "replay", verify=False)
            except ValueError as e:
                raise SystemExit(f"cannot {'resume' if resuming else 'fork'} from {folder}: {e}") from None
        schedule.load_state_dict({"hgg_stopped_at": counters["hgg_stopped_at"]})
        print(f"{'resumed' if resuming else 'forked'} from {folder} at cycle {counters['cycle']} ({counters['env_steps']} env steps, "
              f"replay {rb.n_episodes} episodes)", flush=True)
    # --- collection: the batched env here, or TorchRL's MultiSyncCollector over worker processes, whose envs get
    # their starts and HGG's goals from a shared table this process fills before every batch ------------------
    workers = cfg.collector_workers
    if workers > 1:
        table = AssignmentTable(cfg.episodes)
        n_local = cfg.episodes // workers
        factories = [WorkerEnvFactory(cfg, n_local, cfg.seed + 1000 * (i + 1), table.path, cfg.episodes, i * n_local)
                     for i in range(workers)]
        collector = MultiSyncCollector(factories, explore, frames_per_batch=cfg.episodes * horizon, total_frames=-1,
                                       reset_at_each_iter=True, cat_results="stack",
                                       init_random_frames=max(0, cfg.warmup_steps - counters["env_steps"]))
        batches = iter(collector)

    try:                                    # a full disk or another I/O error: one line, the checkpoints untouched
        run_folder.write_text("config.json", json.dumps(cfg.to_dict(), indent=2))
        record_start(run_dir, start="resumed" if resuming else "forked" if cfg.fork_from else "new",  # machine,
                     cycle=counters["cycle"])                                       # versions, commit: starts.jsonl
        # the logs as at the checkpoint (a fresh start: none): rows of the cycles redone after a kill are logged once
        for warning in run_folder.restore_logs(state.get("logs") if resuming else {}):
            print(f"warning: {warning}", flush=True)
        logger = make_logger(cfg.logger, run_dir, exp_name="log")   # CSV, teed to TensorBoard / W&B / MLflow
    except (RunFolderError, OSError) as e:
        raise SystemExit(f"cannot write to {run_dir}: {e}") from None

    # --- training ------------------------------------------------------------------------------------------
    total_cycles = epochs * cfg.cycles if cfg.max_cycles is None else min(epochs * cfg.cycles, cfg.max_cycles)
    line = reach_line(cfg.task.name)       # the paper's line of the task {N: (value, relation)}, or None
    t_start = time.perf_counter() - counters["wall_clock"]
    cpu_start = time.process_time() - counters["cpu_time"]
    while counters["cycle"] < total_cycles:
        t0 = time.perf_counter()
        cycle = counters["cycle"]
        eta = schedule.eta_at(cycle)
        for p in penalties:
            p.eta = eta
        warm = counters["env_steps"] < cfg.warmup_steps
        if workers > 1:
            # this process draws the target pairs, matches them (HGG) and hands starts and goals to the workers
            xy, targets = base_env.sample_start_goal(cfg.episodes, target_rng.rng)
            ag0 = torch.as_tensor(np.c_[xy, np.full(len(xy), task.puck_z)], dtype=torch.float32)
            targets = torch.as_tensor(targets, dtype=torch.float32)
            if method.hgg and sampler.active:
                goals = sampler.sample(ag0, targets).to(torch.float32)
                hgg_goals.last_targets, hgg_goals.last_goals = targets, goals
            else:
                goals = targets
                hgg_goals.last_targets = hgg_goals.last_goals = None
            # the batch seed: the workers reseed their envs and noise from it, so a resumed run repeats this one
            table.write(xy, goals, seed=int(target_rng.rng.integers(2 ** 31)))
            batch = next(batches).reshape(cfg.episodes, horizon)               # [workers, n_local, T] -> [episodes, T]
        else:
            with torch.no_grad():
                batch = env.rollout(horizon, random_policy if warm else explore, auto_reset=True,
                                    break_when_any_done=False)               # [episodes, T]
        t_collect = time.perf_counter() - t0
        new_rows = rb.extend_episodes(batch.select(*stored, ("next", "reward"), ("next", "done"), ("next", "terminated"),
                                        *[("next", k) for k in stored if k != "action"], strict=False))
        counters["env_steps"] += batch.numel()
        counters["episodes"] += cfg.episodes
        for _ in range(cfg.episodes):                                         # one HER batch per stored episode
            sample = rb.sample()
            normalizer.update(sample)
            normalizer.update(sample, ("next",))
        achieved = torch.cat([batch["achieved_goal"][:, :1], batch["next", "achieved_goal"]], dim=1)
        pool.extend(achieved, batch[:, 0].select(*init_keys))
        if method.hgg and hgg_goals.last_goals is not None:
            if not sampler.update_stop(hgg_goals.last_goals, hgg_goals.last_targets) and counters["hgg_stopped_at"] is None:
                counters["hgg_stopped_at"] = cycle                              # the penalty's second warm-up
                schedule.observe(cycle, hgg_active=False)

        t1 = time.perf_counter()
        stats = []
        if counters["env_steps"] >= cfg.warmup_steps:
            for _ in range(cfg.episodes):
                for _ in range(cfg.updates_per_episode):
                    out = learner.update(rb.sample())
                    counters["updates"] += 1
                stats.append(out)
                learner.target_update()
        if policy is not agent.policy and not isinstance(policy, PolicyOnDevice):
            sync_module(agent.policy, policy)
        if workers > 1:
            collector.update_policy_weights_()                                 # the workers act with the new policy
        t_update = time.perf_counter() - t1

        t2 = time.perf_counter()
        tested = (cycle + 1) % cfg.eval_every == 0 or cycle + 1 == total_cycles
        test = evaluate(eval_env, policy, goal_centres=task.goal_centres) if tested and tester is None else None
        counters["cycle"] += 1
        arrived = [(counters["cycle"], test, None)] if test is not None else []    # (step, result, best state)
        if tester is not None:
            if tested:   # what a "best" checkpoint of this step holds, should its test turn out best
                tester.submit(counters["cycle"], policy, payload={
                    "config": cfg.fingerprint(), "perception": digest, "loss": {k: v.detach().clone() for k, v in
                                                                               loss.state_dict().items()},
                    "counters": {**counters, "wall_clock": time.perf_counter() - t_start,
                                 "cpu_time": time.process_time() - cpu_start}})
            arrived += tester.wait_all() if counters["cycle"] == total_cycles else tester.ready()
        t_eval = time.perf_counter() - t2
        counters["wall_clock"] = time.perf_counter() - t_start              # after the last cycle's test
        counters["cpu_time"] = time.process_time() - cpu_start              # this process's CPU seconds, all threads
        train_success = batch["next", "is_success"][:, -1].float().mean().item()
        # how often this cycle's episodes are drawn against their buffer share (near 0: starved, a parked policy)
        newest_ratio = rb.sampler.sampling_ratio(new_rows // horizon, rb.n_episodes) if cfg.energy else 1.0
        metrics = {
            "train/success": train_success, "train/hgg_active": float(method.hgg and sampler.active),
            "train/pool": float(len(pool)), "time/collect": t_collect, "time/update": t_update,
            "train/hgg_goal_to_target": (float((hgg_goals.last_goals - hgg_goals.last_targets).norm(dim=-1).mean())
                                         if hgg_goals.last_goals is not None else 0.0),
            "time/eval": t_eval, "time/wall_clock": counters["wall_clock"],
            "time/cpu": counters["cpu_time"], "train/eta": eta,
            "train/energy_newest_ratio": newest_ratio,
            "counters/env_steps": float(counters["env_steps"]), "counters/updates": float(counters["updates"]),
        }
        if hgg_goals.last_goals is not None:   # the same in HGG's own distance (the graph's, round the obstacles)
            d = torch.as_tensor(sampler.distance(hgg_goals.last_goals.double(), hgg_goals.last_targets.double()))
            finite = d < UNREACHABLE
            metrics["train/hgg_goal_distance"] = float(d[finite].mean()) if finite.any() else float("nan")
        if test is not None:
            metrics.update(_test_metrics(test))
        if stats:
            s = torch.stack(stats).mean()
            metrics.update({f"loss/{k}": float(s[k]) for k in ("loss_actor", "loss_value", "q_pi", "target_value")})
        for k, v in metrics.items():
            logger.log_scalar(k, v, step=counters["cycle"])
        best = None                             # the best of the tests handed back this cycle, if one beats the record
        reached = None                          # the first test ever at the paper's line, if handed back this cycle
        for step, result, payload in arrived:
            if payload is not None:             # an asynchronous test: logged at its own cycle, with its cost
                for k, v in {**_test_metrics(result), "time/test_wall": result["seconds"],
                             "time/test_cpu": result["cpu_seconds"]}.items():
                    logger.log_scalar(k, v, step=step)
            if line is not None and counters["reached_at"] is None and reached is None and meets_line(result, line):
                reached = (step, result, payload)
            if result["success"] > counters["best_success"]:
                counters["best_success"] = result["success"]
                best = (step, result, payload)
        handed = arrived
        if reached is not None:
            counters["reached_at"] = reached[0]
            print(f"the test of cycle {reached[0]} meets the paper's line {line}", flush=True)
        state = {
            "config": cfg.fingerprint(), "perception": digest, **learner.state_dict(),
            "schedule": schedule.state_dict(), "sampler": sampler.state_dict(),
            "value_weight": sampler.value_weight, "counters": dict(counters), "rng": rng_state([base_env, eval_rng, target_rng]),
            "test": test, "tests": tester.state_dict() if tester is not None else None,
            "logs": run_folder.log_state(),  # every log file's length, fsynced: a resume cuts the logs back to it
        }
        try:                                    # an I/O error (a full disk): one line, the previous checkpoints kept
            if best is not None:                # before "latest": a kill in between redoes this cycle and its test
                step, result, payload = best
                save_checkpoint(run_dir, step, _tested_state(state, result, payload, best_success=result["success"]),
                                tag="best", keep=max(1, cfg.keep_best))
            if reached is not None:             # likewise
                step, result, payload = reached
                save_checkpoint(run_dir, step, _tested_state(state, result, payload, reached_at=step), tag="reached",
                                keep=1)
            # the replay buffer's new rows only: older chunks are hard-linked from the checkpoints still there
            extra = ({"replay": functools.partial(rb.save_to, link_from=[c / "replay" for c in list_checkpoints(run_dir)])}
                     if cfg.save_replay else None)
            save_checkpoint(run_dir, counters["cycle"], state, extra_dirs=extra)
        except CheckpointError as e:
            raise SystemExit(str(e)) from None
        test_msg = "test -"
        if handed:
            step, result, _ = handed[-1]
            test_msg = (f"test {result['success']:.2f} (N0 {result['success_N0']:.2f}, untouched "
                        f"{result['outcome_untouched']:.2f})" + (f" of cycle {step}" if tester is not None else ""))
        best_msg = f"{counters['best_success']:.2f}" if counters["best_success"] >= 0 else "-"
        print(f"[{cfg.task.name} {method.name} s{cfg.seed}] epoch {cycle // cfg.cycles} cycle "
              f"{cycle % cfg.cycles + 1}/{cfg.cycles} | steps {counters['env_steps']} updates {counters['updates']} | "
              f"train {train_success:.2f} {test_msg} best {best_msg} | "
              f"hgg {'on' if method.hgg and sampler.active else 'off'} pool "
              f"{len(pool)} | collect {t_collect:.1f}s update {t_update:.1f}s eval {t_eval:.1f}s | "
              f"{counters['wall_clock'] / 60:.1f} min", flush=True)
    if workers > 1:
        collector.shutdown()
        table.close()
    if tester is not None:
        tester.close()
    result = {"task": cfg.task.name, "method": method.name, "seed": cfg.seed, **counters}
    try:
        run_folder.write_text("result.json", json.dumps(result, indent=2))
    except RunFolderError as e:
        raise SystemExit(str(e)) from None
    run_folder.release()
    print(json.dumps(result), flush=True)
    return counters["best_success"]


if __name__ == "__main__":
    main()
