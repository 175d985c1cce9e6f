"""Why a run parks or collapses, measured from its logs and kept checkpoints (issue 53, the diagnosis).

From ``<run_dir>/log/scalars/*.csv`` (:func:`bbhgg.train.run_logs.read_scalar`): the **parked** stretches (tests with
``test/outcome_untouched`` > ``parked``, the puck left alone in most episodes) and the **collapsing** ones (tests
whose ``test/success`` fell at least ``drop`` below the best test before them). Then for every kept checkpoint
(``latest-*``, ``best-*``, ``reached-*``, or the ``tags`` given), read through :func:`bbhgg.train.builder.restore_run`,
on ``episodes`` deterministic test episodes with the same seed (``recipes/compare_checkpoints.py``'s protocol):

* **the critic on crossing against parking**: over all steps of the episodes, ``Q(s, pi(s))`` of the policy's own
  action against ``Q(s, 0)`` (the arm held still) and ``Q(s, retreat)`` (the gripper stepped straight away from
  the puck), as ``q_pi - q_still`` and ``q_pi - q_retreat`` (> 0: the critic prefers what the policy does), on the
  states of the crossing successes and of the parked (untouched) failures separately, beside those groups' true
  discounted returns (``compare_checkpoints.discounted_return``): a critic that values parking above crossing where
  crossing's return is higher points at the critic, one that values crossing higher while the actor parks at the
  actor (a local optimum);
* **what HER and the energy sampler feed the updates** (checkpoints with a replay buffer, ``latest-*``):
  ``batches`` sampled batches of the stored buffer, as the training loop draws them: the share of relabelled goals
  equal to their episode's start position (``her_goal_is_start``: "the puck did not move", within ``still_m``), the
  share of sampled rows from untouched episodes (the puck moved less than ``still_m``) and from the newest
  ``newest`` episodes (the last cycle's by default), against those episodes' share of the buffer;
* **how the networks move**: between consecutive checkpoints, the relative change ``|theta_b - theta_a| /
  |theta_a|`` of the actor, the critic(s) and their targets, and per checkpoint the live-target distance
  ``|theta - theta'| / |theta|``;
* **the target actor's test** (``target_test=true``): the same episodes played by the target actor (the Polyak
  average of the actor the critic's targets use, ``SoftUpdate(tau)``) beside the live actor's, success at N = 0 /
  2 / 4: whether the averaged policy holds where the live one swings (the late churn).

Prints tables, then one JSON line::

    python recipes/diagnose.py run_dir=runs/FetchMovingObstacle/bbox_hgg/seed31 [tags=[latest,best]] [episodes=100] \
        [target_test=true]

The replay buffer is read without unpickling (the checkpoint format's JSON and safetensors files): :func:`read_replay`.
"""
from __future__ import annotations

import contextlib
import json
import os
import re
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("LP_NUM_THREADS", "0")

import hydra  # noqa: E402
import numpy as np  # noqa: E402
import torch  # noqa: E402
from omegaconf import DictConfig, OmegaConf  # noqa: E402

from bbhgg.train.builder import make_task_env, restore_run  # noqa: E402
from bbhgg.train.evaluate import deterministic_rollout, episode_metrics, episode_outcomes  # noqa: E402
from bbhgg.train.run_logs import read_scalar  # noqa: E402

CHECKPOINT = re.compile(r"^(latest|best|reached)-(\d+)$")


# --- the logs ------------------------------------------------------------------------------------------------
def stretches(cycles: list[int], flags: list[bool]) -> list[list[int]]:
    """Runs of consecutive flagged entries as ``[first cycle, last cycle]``.

    Examples:
        >>> stretches([2, 4, 6, 8, 10], [False, True, True, False, True])
        [[4, 6], [10, 10]]
    """
    out, start, prev = [], None, None
    for c, f in zip(cycles, flags):
        if f and start is None:
            start = c
        if not f and start is not None:
            out.append([start, prev])
            start = None
        prev = c
    if start is not None:
        out.append([start, prev])
    return out


def log_stretches(run_dir: Path, parked: float = 0.5, drop: float = 0.3) -> dict:
    """The parked and collapsing stretches of a run's per-cycle tests (see the module docstring)."""
    test = read_scalar(run_dir, "test/success")
    untouched = read_scalar(run_dir, "test/outcome_untouched")
    cycles = sorted(test)
    best, collapsed = -1.0, []
    for c in cycles:
        collapsed.append(best >= 0 and test[c] <= best - drop)
        best = max(best, test[c])
    uc = sorted(untouched)
    return {"tests": len(cycles), "best_test": max(test.values()) if test else None,
            "parked": stretches(uc, [untouched[c] > parked for c in uc]) if uc else None,
            "collapsing": stretches(cycles, collapsed), "parked_threshold": parked, "drop": drop}


# --- the critic ----------------------------------------------------------------------------------------------
def q_of(loss, x: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
    """``Q(x, a)`` ``[B, 1]`` of a loss's live critic (the min over TD3's critics, as its targets use)."""
    if hasattr(loss, "q_values"):
        return loss.q_values(x, action).min(0).values
    return loss._critic(x, action)


def retreat_action(observation: torch.Tensor, action_dim: int) -> torch.Tensor:
    """A unit step of the gripper straight away from the puck in the table plane (observation[6:8] is the
    puck's position relative to the gripper, ``bbhgg.envs.fetch.OBSERVATION_LAYOUT``), the gripper command 0.

    Examples:
        >>> obs = torch.zeros(1, 25); obs[0, 6:8] = torch.tensor([0.3, 0.4])
        >>> retreat_action(obs, 4)
        tensor([[-0.6000, -0.8000,  0.0000,  0.0000]])
    """
    a = torch.zeros(*observation.shape[:-1], action_dim)
    rel = observation[..., 6:8]
    a[..., :2] = -rel / rel.norm(dim=-1, keepdim=True).clamp_min(1e-6)
    return a


@torch.no_grad()
def critic_probe(agent, cfg, td, goal_centres) -> dict:
    """The critic's view of crossing against parking on a rollout ``td`` ``[E, T]`` of ``agent``'s policy."""
    loss = agent.loss
    flat = td.exclude("next").reshape(-1)
    x = agent.normalizer.normalize(flat)
    a_dim = flat["action"].shape[-1]
    q_pi = q_of(loss, x, loss._actor(x)).reshape(td.shape)
    q_still = q_of(loss, x, torch.zeros_like(flat["action"])).reshape(td.shape)
    q_back = q_of(loss, x, retreat_action(flat["observation"], a_dim)).reshape(td.shape)
    reward = td["next", "reward"][..., 0]
    ret = (reward * cfg.gamma ** torch.arange(reward.shape[-1], dtype=reward.dtype)).sum(-1)   # compare_checkpoints'
    success = td["next", "is_success"][:, -1, 0].bool()
    moved = (td["next", "achieved_goal"][:, -1, :2] - td["achieved_goal"][:, 0, :2]).norm(dim=-1) >= 0.01
    groups = {"all": torch.ones_like(success), "crossing_success": success, "parked": ~success & ~moved}
    out = {"outcomes": {k: v for k, v in episode_outcomes(td, goal_centres).items()
                        if k in ("clean", "touched", "untouched", "short", "missed", "overshot")}}
    for name, m in groups.items():
        n = int(m.sum())
        out[name] = {"episodes": n} if n == 0 else {
            "episodes": n, "return": ret[m].mean().item(), "q0_pi": q_pi[m, 0].mean().item(),
            "q_pi": q_pi[m].mean().item(), "q_pi_minus_still": (q_pi - q_still)[m].mean().item(),
            "q_pi_minus_retreat": (q_pi - q_back)[m].mean().item(),
            "still_preferred": (q_still > q_pi)[m].float().mean().item()}
    return out


# --- the replay buffer ---------------------------------------------------------------------------------------
@torch.no_grad()
def replay_feed(rb, *, batches: int = 20, newest: int = 50, still_m: float = 0.01,
                generator_seed: int = 0) -> dict:
    """What ``batches`` batches of a :class:`~bbhgg.replay.HindsightReplayBuffer` feed the updates.

    Returns:
        ``her_goal_is_start`` (the share of relabelled goals within ``still_m`` of their episode's start
        position), ``untouched_rows`` / ``untouched_buffer`` (the share of sampled rows from episodes whose puck
        moved less than ``still_m``, and of such episodes in the buffer), ``newest_rows`` / ``newest_buffer`` (the
        same for the newest ``newest`` episodes written) and ``rows``.
    """
    storage = rb._storage
    T, n_ep = rb.horizon, rb.n_episodes
    if n_ep == 0:
        raise ValueError("the replay buffer is empty")
    ag = storage._storage.get("achieved_goal")[: n_ep * T].reshape(n_ep, T, -1)
    ag_end = storage._storage.get(("next", "achieved_goal"))[: n_ep * T].reshape(n_ep, T, -1)[:, -1]
    start = ag[:, 0]
    untouched = (ag_end[:, :2] - start[:, :2]).norm(dim=-1) < still_m
    written = int(rb.write_count) // T
    newest = min(newest, n_ep)
    new = torch.zeros(n_ep, dtype=torch.bool)
    new[(written - 1 - torch.arange(newest)) % n_ep] = True
    state = torch.get_rng_state()
    torch.manual_seed(generator_seed)
    try:
        goal_start = rows_untouched = rows_new = n_rows = n_her_rows = 0
        for _ in range(batches):
            data, info = rb.sample(return_info=True)
            idx = torch.as_tensor(info["index"][0] if isinstance(info["index"], tuple) else info["index"])
            ep = idx // T
            n_her = int(len(idx) * rb.her_ratio)
            g = data["desired_goal"][:n_her]
            goal_start += int(((g[:, :2] - start[ep[:n_her], :2]).norm(dim=-1) < still_m).sum())
            rows_untouched += int(untouched[ep].sum())
            rows_new += int(new[ep].sum())
            n_rows += len(idx)
            n_her_rows += n_her
    finally:
        torch.set_rng_state(state)
    return {"episodes": n_ep, "rows": n_rows, "her_rows": n_her_rows,
            "her_goal_is_start": goal_start / n_her_rows if n_her_rows else None,
            "untouched_rows": rows_untouched / n_rows, "untouched_buffer": untouched.float().mean().item(),
            "newest": newest, "newest_rows": rows_new / n_rows, "newest_buffer": newest / n_ep}


def read_replay(folder: Path, cfg):
    """The replay buffer a checkpoint folder holds (``<folder>/replay``, written by
    :meth:`~bbhgg.replay.HindsightReplayBuffer.save_to`) as a :class:`~bbhgg.replay.HindsightReplayBuffer`,
    restored with :meth:`~bbhgg.replay.HindsightReplayBuffer.load_from` (JSON and safetensors: nothing is
    unpickled; every chunk's SHA-256 checked). None if the folder has no replay buffer.

    Raises:
        ValueError: a file is missing, damaged or does not match the run's config.
    """
    from bbhgg.envs import get_task
    from bbhgg.replay import HindsightReplayBuffer
    from bbhgg.train.builder import reward_fn

    replay = Path(folder) / "replay"
    if not replay.is_dir():
        return None
    try:
        meta = json.loads((replay / "replay.json").read_text())
        capacity_episodes = int(meta["capacity_episodes"])
    except (OSError, ValueError, KeyError, TypeError) as e:
        raise ValueError(f"{replay}: no readable replay.json ({type(e).__name__}: {e})") from None
    task = get_task(cfg.task.name)
    rb = HindsightReplayBuffer(reward_fn(cfg, task.distance_threshold), horizon=horizon_of(cfg),
                               capacity_episodes=capacity_episodes, energy=cfg.energy,
                               her_ratio=cfg.her_ratio, batch_size=cfg.batch_size)
    rb.load_from(replay, verify=True)
    return rb


def horizon_of(cfg) -> int:
    """The episode length of a run's task (its env's ``horizon``)."""
    from bbhgg.envs import make_env

    env = make_env(cfg.task.name, 1, seed=0)
    try:
        return int(env.horizon)
    finally:
        env.close()


# --- how the networks move -----------------------------------------------------------------------------------
GROUPS = {"actor": "actor_network_params.", "target_actor": "target_actor_network_params.",
          "critic": ("value_network_params.", "qvalue_network_params."),
          "target_critic": ("target_value_network_params.", "target_qvalue_network_params.")}


def _vector(loss_state: dict, prefix) -> torch.Tensor | None:
    prefixes = (prefix,) if isinstance(prefix, str) else prefix
    parts = [v.detach().double().flatten() for k, v in sorted(loss_state.items())
             if isinstance(v, torch.Tensor) and k.startswith(prefixes)]
    return torch.cat(parts) if parts else None


def network_moves(a: dict, b: dict) -> dict:
    """``|theta_b - theta_a| / |theta_a|`` per network group of two loss state dicts (a checkpoint's ``"loss"``).

    Examples:
        >>> a = {"actor_network_params.w": torch.ones(4), "value_network_params.w": torch.ones(4)}
        >>> b = {"actor_network_params.w": torch.tensor([1.0, 1.0, 1.0, 3.0]), "value_network_params.w": torch.ones(4)}
        >>> network_moves(a, b)
        {'actor': 1.0, 'critic': 0.0}
    """
    out = {}
    for name, prefix in GROUPS.items():
        va, vb = _vector(a, prefix), _vector(b, prefix)
        if va is not None and vb is not None and va.shape == vb.shape:
            out[name] = float((vb - va).norm() / va.norm().clamp_min(1e-12))
    return out


def target_lag(loss_state: dict) -> dict:
    """``|theta - theta'| / |theta|``: how far each target network trails its live network."""
    out = {}
    for live, target in (("actor", "target_actor"), ("critic", "target_critic")):
        v, t = _vector(loss_state, GROUPS[live]), _vector(loss_state, GROUPS[target])
        if v is not None and t is not None and v.shape == t.shape:
            out[live] = float((v - t).norm() / v.norm().clamp_min(1e-12))
    return out


# --- the recipe ----------------------------------------------------------------------------------------------
def target_actor(agent) -> contextlib.AbstractContextManager:
    """A context in which ``agent.policy`` acts with its loss's target actor (``target_actor_network_params``, the
    Polyak average of the actor that DDPG's and TD3's targets use) instead of the live one; left, the live actor's
    parameters are back.

    Examples:
        >>> from types import SimpleNamespace
        >>> from tensordict import TensorDict
        >>> from bbhgg.modules import InputNormalizer, make_actor_critic
        >>> from bbhgg.train.learner import LearnerConfig, make_learner
        >>> n = InputNormalizer(["observation"], [4])
        >>> policy, actor, critic = make_actor_critic(n, 2, hidden=8)
        >>> loss = make_learner(LearnerConfig(), actor, critic, n).loss
        >>> with torch.no_grad():
        ...     _ = loss.target_actor_network_params.apply_(lambda p: p.add_(0.5))
        >>> td = TensorDict({"observation": torch.ones(1, 4)}, [1])
        >>> live = policy(td.clone())["action"]
        >>> with target_actor(SimpleNamespace(loss=loss, actor=actor, policy=policy)):
        ...     moved = not torch.equal(policy(td.clone())["action"], live)
        >>> moved, torch.equal(policy(td.clone())["action"], live)
        (True, True)
    """
    return agent.loss.target_actor_network_params.to_module(agent.actor)


def success_figures(td) -> dict:
    """Success (no collision criterion) and at N = 0 / 2 / 4 of a rollout ``[E, T]``."""
    m = episode_metrics(td)
    return {k: m[k] for k in ("success", "success_N0", "success_N2", "success_N4")}


def kept_checkpoints(run_dir: Path) -> list[str]:
    """The checkpoint folders of a run (``latest-*``, ``best-*``, ``reached-*``), by cycle then name."""
    found = [(int(m.group(2)), p.name) for p in run_dir.iterdir() if p.is_dir() and (m := CHECKPOINT.match(p.name))]
    return [name for _, name in sorted(found)]


def diagnose(run_dir: Path, tags: list[str] | None = None, episodes: int = 100, seed: int = 20261213,
             batches: int = 20, newest: int | None = None, parked: float = 0.5, drop: float = 0.3,
             still_m: float = 0.01, target_test: bool = False) -> dict:
    from bbhgg.envs import get_task

    run_dir = Path(run_dir)
    out = {"run": str(run_dir), "logs": log_stretches(run_dir, parked, drop), "checkpoints": {}}
    names = tags or kept_checkpoints(run_dir)
    if not names:
        raise ValueError(f"no checkpoint folders (latest-*, best-*, reached-*) in {run_dir}")
    previous = None
    for tag in names:
        run = restore_run(run_dir, tag, episodes, seed)            # the same seed: the same episodes for every tag
        cfg, agent, state = run.cfg, run.agent, run.state
        goal_centres = get_task(cfg.task.name).goal_centres
        td = deterministic_rollout(run.env, agent.policy)
        run.env.close()
        row = {"folder": run.folder.name, "cycle": state["counters"]["cycle"],
               "critic": critic_probe(agent, cfg, td, goal_centres), "target_lag": target_lag(state["loss"])}
        if target_test:                     # the same episodes (a new env of the same seed), the target actor playing
            env = make_task_env(cfg, episodes, seed)
            with torch.no_grad(), target_actor(agent):
                td_target = deterministic_rollout(env, agent.policy)
            env.close()
            row["policies"] = {"live": success_figures(td), "target": success_figures(td_target)}
        if previous is not None:
            row["moved_since"] = {"from": previous[0], **network_moves(previous[1], state["loss"])}
        rb = read_replay(run.folder, cfg)
        if rb is not None:
            row["replay"] = replay_feed(rb, batches=batches, newest=newest or cfg.episodes, still_m=still_m)
        out["checkpoints"][tag] = row
        out["task"], out["gamma"] = cfg.task.name, cfg.gamma
        previous = (run.folder.name, {k: v.clone() for k, v in state["loss"].items() if isinstance(v, torch.Tensor)})
    out.update({"episodes": episodes, "seed": seed})
    return out


def _f(v, d=2) -> str:
    return "-" if v is None else f"{v:.{d}f}"


def print_report(out: dict) -> None:
    logs = out["logs"]
    print(f"{out['run']}: {logs['tests']} tests, best {_f(logs['best_test'])}; parked (untouched > "
          f"{logs['parked_threshold']}): {logs['parked'] if logs['parked'] is not None else 'not logged'}; "
          f"collapsing (>= {logs['drop']} below the best before): {logs['collapsing']}")
    print("| checkpoint (cycle) | group | episodes | return | Q(s0, pi) | Q(s, pi) | Q(pi) - Q(still) | "
          "Q(pi) - Q(retreat) | still preferred |")
    print("|---|---|---|---|---|---|---|---|---|")
    for tag, row in out["checkpoints"].items():
        for g in ("all", "crossing_success", "parked"):
            c = row["critic"][g]
            print(f"| {tag} ({row['cycle']}) | {g} | {c['episodes']} | {_f(c.get('return'))} | {_f(c.get('q0_pi'))} | "
                  f"{_f(c.get('q_pi'))} | {_f(c.get('q_pi_minus_still'), 3)} | {_f(c.get('q_pi_minus_retreat'), 3)} | "
                  f"{_f(c.get('still_preferred'))} |")
    print("\n| checkpoint | HER goal = start | untouched rows (buffer) | newest rows (buffer) | actor moved | "
          "critic moved | target actor moved | target critic moved | actor / critic target lag |")
    print("|---|---|---|---|---|---|---|---|---|")
    for tag, row in out["checkpoints"].items():
        r, m, lag = row.get("replay"), row.get("moved_since", {}), row["target_lag"]
        rep = ("- | - | -" if r is None else f"{_f(r['her_goal_is_start'], 3)} | {_f(r['untouched_rows'], 3)} "
               f"({_f(r['untouched_buffer'], 3)}) | {_f(r['newest_rows'], 3)} ({_f(r['newest_buffer'], 3)})")
        print(f"| {tag} | {rep} | {_f(m.get('actor'), 4)} | {_f(m.get('critic'), 4)} | {_f(m.get('target_actor'), 4)} | "
              f"{_f(m.get('target_critic'), 4)} | {_f(lag.get('actor'), 4)} / {_f(lag.get('critic'), 4)} |")
    rows = [(tag, row["policies"]) for tag, row in out["checkpoints"].items() if "policies" in row]
    if rows:
        print("\n| checkpoint | live actor: success, N0 / N2 / N4 | target actor: success, N0 / N2 / N4 |")
        print("|---|---|---|")
        for tag, p in rows:
            print(f"| {tag} | " + " | ".join(f"{_f(p[w]['success'])}, {_f(p[w]['success_N0'])} / "
                                             f"{_f(p[w]['success_N2'])} / {_f(p[w]['success_N4'])}"
                                             for w in ("live", "target")) + " |")


@hydra.main(config_path="conf", config_name="diagnose", version_base="1.3")
def main(dcfg: DictConfig) -> dict:
    torch.set_num_threads(int(dcfg.threads))
    tags = OmegaConf.to_container(dcfg.tags) if dcfg.tags else None
    try:                                    # refused if made with other encoder or index files than these
        out = diagnose(Path(hydra.utils.to_absolute_path(dcfg.run_dir)), tags, int(dcfg.episodes), int(dcfg.seed),
                       int(dcfg.batches), dcfg.newest, float(dcfg.parked), float(dcfg.drop), float(dcfg.still_m),
                       bool(dcfg.target_test))
    except ValueError as e:
        raise SystemExit(str(e)) from None
    out["run"] = str(dcfg.run_dir)          # as given (relative paths stay relative: the output may be committed)
    print_report(out)
    print(json.dumps(out))
    return out


if __name__ == "__main__":
    main()
