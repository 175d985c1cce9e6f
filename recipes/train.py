"""Train and test HER / HGG / G-HGG / Real / Bbox-HGG on a task, HGG-paper style (paper Sec. III-C to V-D).

    python recipes/train.py benchmark=FetchMovingObstacle seed=0     # one named config per result (conf/benchmark)
    python recipes/train.py task=FetchPush method=hgg experiment=small run_dir=runs/x   # any field of the config

Per cycle: reset the envs (HGG matches one exploration goal per env), roll out one episode in each with
exploration, store the episodes, update the normaliser and the trajectory pool, then ``updates_per_episode``
updates per episode with a soft target update after each group, then test ``eval_episodes`` deterministic
episodes (every ``eval_every`` cycles; with ``eval_async`` in a worker, whose idle core the learner then takes).
Logs: ``<run_dir>/log``; checkpoints ``latest``, ``best`` (the run's best test), ``reached`` (the first at the
paper's line); with ``average_cycles`` > 0 an exponential average of the actor is tested too, on the same
episodes (logs ``test_average/``, checkpoints ``best_average``, ``reached_average``; training unchanged);
rerunning the same command resumes after a kill.
"""
from __future__ import annotations

import json
import os
import sys
import time

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("LP_NUM_THREADS", "0")

import hydra  # noqa: E402
import torch  # noqa: E402
from omegaconf import DictConfig  # noqa: E402
from torchrl.envs.utils import RandomPolicy  # noqa: E402

from bbhgg._precision import resolve_precision  # noqa: E402
from bbhgg.hgg import HGGSampler, TrajectoryPool  # noqa: E402
from bbhgg.replay import HindsightReplayBuffer  # noqa: E402
from bbhgg.train import CheckpointError, parse_config, save_checkpoint  # noqa: E402
from bbhgg.train.builder import (make_acting_policy, make_agent, make_distance, make_exploration,  # noqa: E402
                                 make_task_env, penalty_holders, perception_digest, policy_keys, replay_keys, reward_fn)
from bbhgg.train.checkpoint import replay_dirs  # noqa: E402
from bbhgg.train.collect import hgg_goal_metrics, hgg_value_weight, make_collector  # noqa: E402
from bbhgg.train.config import register_configs, resolve_device  # noqa: E402
from bbhgg.train.learner import LEARNERS, CriticValue  # noqa: E402
from bbhgg.train.loggers import make_logger  # noqa: E402
from bbhgg.train.paper import reach_line  # noqa: E402
from bbhgg.train.provenance import record_start  # noqa: E402
from bbhgg.train.resume import restore, rng_state, seed_everything  # noqa: E402
from bbhgg.train.run_folder import RunFolder, RunFolderError  # noqa: E402
from bbhgg.train.schedules import EnergyShare, PenaltyHolders, PenaltySchedule  # noqa: E402
from bbhgg.train.update import update_normalizer  # noqa: E402
from bbhgg.train.testing import RankedTests, make_tester, result_summary, tested_payload  # noqa: E402
from bbhgg.train.threads import IdleCoreThreads  # noqa: E402
from bbhgg.transforms import HGGGoalTransform  # noqa: E402

register_configs()   # the dataclasses: the schema and the defaults of recipes/conf/train.yaml


@hydra.main(config_path="conf", config_name="train", version_base="1.3")
def main(dcfg: DictConfig) -> float:
    try:                                     # every field by type and range, before anything is written
        cfg = parse_config(dcfg)
        device = resolve_device(cfg.device)  # learner, encoder, acting policy; MuJoCo and the renderer: the CPU
    except ValueError as e:                  # one line naming the field, exit status 2, no run folder made
        print(e, file=sys.stderr, flush=True)
        raise SystemExit(2) from None
    # the run folder, locked before anything is written there (a second trainer is refused with a line naming
    # this one); resume=false into a folder holding a run is refused unless overwrite=true moves it aside
    run_folder = RunFolder(hydra.utils.to_absolute_path(cfg.run_dir))
    try:
        resuming = run_folder.lock().prepare(cfg.resume, cfg.overwrite)
    except RunFolderError as e:
        raise SystemExit(str(e)) from None
    torch.set_num_threads(cfg.threads)
    seed_everything(cfg.seed)
    method = cfg.method

    # --- envs: one training env per episode of a cycle, HGG's goals set at reset; the tests' envs --------------
    pool = TrajectoryPool(method.hgg_pool)
    sampler = HGGSampler(pool, None, c=method.hgg_c, noise=method.hgg_noise, stop_threshold=method.hgg_stop,
                         generator=torch.Generator().manual_seed(cfg.seed))
    hgg_goals = HGGGoalTransform(sampler, enabled=method.hgg)
    env = make_task_env(cfg, cfg.episodes, cfg.seed, extra=[hgg_goals], device=device)
    tester = make_tester(cfg, device)        # between cycles, or (eval_async) in a worker while the next cycle trains
    threads = IdleCoreThreads(cfg.threads, tester,   # cfg.threads beside a running test, every core else
                              dtype=resolve_precision(cfg.learner.precision, device))
    task, horizon = env.base_env.task, env.base_env.horizon
    sampler.distance_threshold = task.distance_threshold

    # --- networks, normaliser, loss, optimisers and target updates (ddpg | td3), exploration -----------------
    agent = make_agent(cfg, env)
    agent.loss.to(device)
    loss, normalizer = agent.loss, agent.normalizer
    policy, sync_policy = make_acting_policy(agent.policy, device, cfg.collector_workers)
    learner = LEARNERS[cfg.learner.name](loss, cfg.learner)
    # an average of the actor over about average_cycles cycles (one update per group), tested beside it
    average = (learner.average_actor(agent.actor, max(1.0, cfg.average_cycles * cfg.episodes))
               if cfg.average_cycles > 0 else None)
    average_policy = make_acting_policy(average.policy(normalizer), device)[0] if average is not None else None
    explore = make_exploration(policy, env.action_spec_unbatched, cfg.explore_sigma, cfg.explore_eps)
    collector = make_collector(cfg, env, explore, RandomPolicy(env.action_spec), hgg_goals, on_step=threads.apply)

    # --- HGG: the distance (Euclidean, or a graph round the method's obstacles), V from the critic, its scale --
    sampler.distance = make_distance(cfg, env, seed=cfg.seed)
    sampler.value_fn = CriticValue(loss, normalizer, device)
    sampler.value_range = (loss.q_min, loss.q_max)
    sampler.value_weight = hgg_value_weight(sampler, env.base_env, cfg.episodes, gamma=cfg.gamma,
                                            lipschitz=method.hgg_lipschitz)
    init_keys = [k for k in policy_keys(cfg) if k != "desired_goal"]   # s_0 of the pool's trajectories

    # --- replay: whole episodes, HER "future" on ag_{t+1..T}, energy-based prioritisation; the penalty's eta --
    schedule = PenaltySchedule.from_method(method)   # eta per cycle (eq. 14, with a warm-up and a ramp or step)
    rb = HindsightReplayBuffer(reward_fn(cfg, task.distance_threshold), horizon=horizon,
                               capacity_episodes=cfg.buffer_episodes, energy=cfg.energy, her_ratio=cfg.her_ratio,
                               batch_size=cfg.batch_size, device=device,
                               recompute="all" if schedule.is_scheduled else "relabelled")
    penalty = PenaltyHolders(schedule, penalty_holders(env, rb.reward_fn))   # the env's reward and HER's
    share = EnergyShare(cfg.energy_uniform, cfg.energy_uniform_below)   # uniform draws mixed into the energy's

    # --- resume a killed run, or fork from another run's checkpoint --------------------------------------------
    digest = perception_digest(cfg)
    counters, logs = restore(cfg, run_folder.path, resuming, digest, learner=learner, sync_policy=sync_policy,
                             sampler=sampler, schedule=schedule, rb=rb, collector=collector, tester=tester,
                             fork_from=hydra.utils.to_absolute_path(cfg.fork_from) if cfg.fork_from else None)
    share.load_state_dict(counters)          # the cycle the energy's new episodes were first starved, if one was
    try:                                     # a full disk or another I/O error: one line, the checkpoints untouched
        run_folder.write_text("config.json", json.dumps(cfg.to_dict(), indent=2))
        record_start(run_folder.path, start="resumed" if resuming else "forked" if cfg.fork_from else "new",
                     cycle=counters["cycle"])          # machine, versions, commit: starts.jsonl
        for warning in run_folder.restore_logs(logs):  # the logs cut back to the checkpoint's lengths
            print(f"warning: {warning}", flush=True)
        logger = make_logger(cfg.logger, run_folder.path, exp_name="log")   # CSV, teed to TensorBoard / W&B / MLflow
    except (RunFolderError, OSError) as e:
        raise SystemExit(f"cannot write to {run_folder.path}: {e}") from None

    # --- training ---------------------------------------------------------------------------------------------
    ranked = [RankedTests(run_folder.path, reach_line(cfg.task.name), cfg.keep_best, policy=p)   # best and reached
              for p in ("live",) + (("average",) if average is not None else ())]       # (best_average, ...)
    t_start, cpu_start = time.perf_counter() - counters["wall_clock"], time.process_time() - counters["cpu_time"]
    while counters["cycle"] < cfg.total_cycles:
        t0, cycle = time.perf_counter(), counters["cycle"]
        eta = penalty.apply(cycle)
        if cfg.energy:
            rb.sampler.uniform = share.current
        threads.apply()
        batch = collector.collect(warm=counters["env_steps"] < cfg.warmup_steps)     # [episodes, T]
        t_collect = time.perf_counter() - t0
        new_rows = rb.extend_episodes(batch.select(*replay_keys(cfg), strict=False))
        counters["env_steps"] += batch.numel()
        counters["episodes"] += cfg.episodes
        update_normalizer(normalizer, rb.sample, cfg.episodes)   # one HER batch per stored episode
        pool.extend_episodes(batch, init_keys)
        if method.hgg and hgg_goals.last_goals is not None:  # HGG's stop rule; eta's second warm-up starts there
            if not sampler.update_stop(hgg_goals.last_goals, hgg_goals.last_targets) and counters["hgg_stopped_at"] is None:
                counters["hgg_stopped_at"] = cycle
                schedule.observe(cycle, hgg_active=False)

        t1, update_threads = time.perf_counter(), threads.apply()   # timing-dependent: logged under time/
        groups = cfg.episodes if counters["env_steps"] >= cfg.warmup_steps else 0
        stats = learner.train_cycle(rb.sample, groups, cfg.updates_per_episode, before_group=threads.apply)
        counters["updates"] += groups * cfg.updates_per_episode
        sync_policy()                        # a CPU copy acting for workers follows the learner
        collector.update_policy_weights()
        t_update = time.perf_counter() - t1

        t2 = time.perf_counter()
        counters["cycle"] += 1
        test, arrived = tester.run(counters["cycle"], cfg.total_cycles, policy, payload=lambda: tested_payload(
            cfg, digest, loss, counters, t_start, cpu_start, average),   # what a "best" checkpoint of a worker's test holds
            average=average_policy)
        t_eval = time.perf_counter() - t2
        counters["wall_clock"] = time.perf_counter() - t_start              # after the last cycle's test
        counters["cpu_time"] = time.process_time() - cpu_start              # this process's CPU seconds
        train_success = batch["next", "is_success"][:, -1].float().mean().item()
        newest = rb.sampler.sampling_ratio(new_rows // horizon, rb.n_episodes) if cfg.energy else 1.0
        counters["energy_starved_at"] = share.observe(cycle, newest)   # the share's start, if it waits for one
        metrics = {
            "train/success": train_success, "train/hgg_active": float(method.hgg and sampler.active),
            "train/pool": float(len(pool)), "train/eta": eta, **hgg_goal_metrics(hgg_goals),
            # how often this cycle's episodes are drawn against their buffer share (near 0: starved)
            "train/energy_newest_ratio": newest,
            **({"train/energy_uniform": rb.sampler.uniform} if cfg.energy_uniform > 0 else {}),   # in force
            "time/collect": t_collect, "time/update": t_update, "time/eval": t_eval, "time/update_threads": update_threads,
            "time/wall_clock": counters["wall_clock"], "time/cpu": counters["cpu_time"],
            "counters/env_steps": float(counters["env_steps"]), "counters/updates": float(counters["updates"]),
            **({f"loss/{k}": float(stats[k]) for k in ("loss_actor", "loss_value", "q_pi", "target_value")}
               if stats is not None else {}),
        }
        for k, v in metrics.items():
            logger.log_scalar(k, v, step=counters["cycle"])
        for r in ranked:                     # each test is logged at its own cycle (a worker's with its cost)
            r.observe(arrived, counters, logger)
        state = {"config": cfg.fingerprint(), "perception": digest, **learner.state_dict(), "counters": dict(counters),
                 "schedule": schedule.state_dict(), "sampler": sampler.state_dict(), "value_weight": sampler.value_weight,
                 "rng": rng_state(collector, tester), "test": test, "tests": tester.state_dict(),
                 "logs": run_folder.log_state()}   # every log file's length: a resume cuts the logs back to it
        try:                                 # an I/O error (a full disk): one line, the previous checkpoints kept
            for r in ranked:                 # before "latest": a kill in between redoes this cycle and its test
                r.save(state)
            save_checkpoint(run_folder.path, counters["cycle"], state,   # with the replay buffer's new rows
                            extra_dirs=replay_dirs(rb, run_folder.path) if cfg.save_replay else None)
        except CheckpointError as e:
            raise SystemExit(str(e)) from None
        best = f"{counters['best_success']:.2f}" if counters["best_success"] >= 0 else "-"
        print(f"[{cfg.task.name} {method.name} s{cfg.seed}] epoch {cycle // cfg.cycles} cycle "
              f"{cycle % cfg.cycles + 1}/{cfg.cycles} | steps {counters['env_steps']} updates {counters['updates']} | "
              f"train {train_success:.2f} {result_summary(arrived, tester.is_async)} best {best} | "
              f"hgg {'on' if method.hgg and sampler.active else 'off'} pool {len(pool)} | collect {t_collect:.1f}s "
              f"update {t_update:.1f}s eval {t_eval:.1f}s | {counters['wall_clock'] / 60:.1f} min", flush=True)
    collector.shutdown()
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
