"""Builds what a run needs from its config: envs with their transforms, the agent, the HGG distance.

The training recipe, the evaluation recipe and the benchmarks build through these functions, so a checkpoint
always meets the networks and inputs it was trained with.
"""
from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import torch
from torchrl.envs import Compose, EnvBase, TransformedEnv
from torchrl.objectives import LossModule

from bbhgg.envs import FetchObstacleEnv, make_env
from bbhgg.modules import InputNormalizer, make_actor_critic
from bbhgg.replay import goal_reward
from bbhgg.train.checkpoint import CheckpointError, load_checkpoint
from bbhgg.train.config import ExperimentConfig, parse_config, upgrade_saved
from bbhgg.train.learner import LEARNERS

__all__ = ["Agent", "policy_keys", "make_task_env", "make_agent", "make_distance", "reward_fn", "perception_files",
           "perception_digest", "check_perception_digest", "WorkerEnvFactory", "RestoredRun", "restore_run",
           "make_acting_policy", "make_exploration", "penalty_holders", "replay_keys"]


@dataclass
class Agent:
    normalizer: InputNormalizer
    policy: torch.nn.Module
    actor: torch.nn.Module
    critic: torch.nn.Module
    loss: LossModule                # the learner's (cfg.learner): HERDDPGLoss, or HERTD3Loss


def policy_keys(cfg: ExperimentConfig) -> list[str]:
    """The policy's inputs, in order: observation, goal, and the obstacle features with the state extension."""
    keys = ["observation", "desired_goal"]
    if cfg.method.state_extension:
        keys.append("obstacle_features")
    return keys


def _extensions(cfg: ExperimentConfig, base: FetchObstacleEnv) -> list:
    out = []
    if cfg.method.state_extension:
        from bbhgg.transforms import ObstacleStateExtension

        out.append(ObstacleStateExtension(dt=base.control_dt, max_distance=cfg.method.max_obstacle_distance))
    if cfg.method.eta < -1:
        from bbhgg.transforms import CollisionPenaltyReward

        out.append(CollisionPenaltyReward(eta=cfg.method.eta, distance_threshold=base.task.distance_threshold))
    return out


def perception_files(cfg: ExperimentConfig) -> tuple[Path, Path]:
    """The trained BboxEncoder and the task's index-inference result a ``boxes=encoder`` method reads.

    ``None`` for both: the encoder and indices shipped in ``bbhgg/perception/assets``. An index file belongs to the
    encoder that made it (slot order), so an own encoder needs its own ``index_dir``.

    Raises:
        FileNotFoundError: either is missing, with the commands that make them.
        ValueError: an own encoder with the shipped indices.
    """
    from bbhgg.perception.shipped import SHIPPED_ENCODER, SHIPPED_INDEX_DIR

    m = cfg.method
    if m.encoder is not None and m.index_dir is None:
        raise ValueError(f"method.encoder={m.encoder} needs its own slot indices: set method.index_dir to the folder "
                         f"of `python recipes/index_inference.py task={cfg.task.name} encoder={m.encoder}` "
                         f"(the shipped indices belong to the shipped encoder)")
    encoder = SHIPPED_ENCODER if m.encoder is None else Path(m.encoder)
    index = (SHIPPED_INDEX_DIR if m.index_dir is None else Path(m.index_dir)) / f"{cfg.task.name}.json"
    if not encoder.is_file():
        raise FileNotFoundError(f"{cfg.method.name} reads the BboxEncoder {encoder}, which does not exist: train it with "
                                f"`python recipes/train_monet.py && python recipes/train_bbox_encoder.py` (or set "
                                f"method.encoder=...)")
    if not index.is_file():
        raise FileNotFoundError(f"{cfg.method.name} reads the slot indices {index}, which do not exist: run "
                                f"`python recipes/index_inference.py task={cfg.task.name} encoder={encoder}` (or set "
                                f"method.index_dir=...)")
    return encoder, index


def perception_digest(cfg: ExperimentConfig) -> dict | None:
    """SHA-256 of the encoder and index files a ``boxes=encoder`` run reads (None for simulator boxes).

    The run fingerprint names these files by path (``method.encoder``, ``method.index_dir``; None for the shipped
    ones), so retrained weights at the same path would go unnoticed; checkpoints also keep this digest, and a
    resume or an evaluation with other file contents is refused.
    """
    if cfg.method.boxes != "encoder":
        return None
    from bbhgg.perception.masks import file_sha256

    encoder, index = perception_files(cfg)
    return {"encoder": file_sha256(encoder), "index": file_sha256(index)}


def check_perception_digest(saved: dict | None, current: dict | None, where) -> None:
    """Refuse a checkpoint made with other encoder or index files than ``current`` (:func:`perception_digest`).

    A checkpoint without a digest (written before digests were kept, 2026-12-15) passes with a warning: it
    cannot be checked, and the shipped encoder changed that day (``bbhgg/perception/assets/PROVENANCE.md``).

    Raises:
        ValueError: the digests differ, naming the files.

    Examples:
        >>> import warnings
        >>> with warnings.catch_warnings(record=True) as w:
        ...     warnings.simplefilter("always")
        ...     check_perception_digest(None, {"encoder": "ab", "index": "cd"}, "runs/x")   # an older checkpoint
        >>> "cannot be checked" in str(w[0].message)
        True
        >>> check_perception_digest({"encoder": "ab", "index": "cd"}, {"encoder": "ef", "index": "cd"}, "runs/x")
        Traceback (most recent call last):
        ...
        ValueError: runs/x was made with other perception files (encoder ab..., now ef...); ...
    """
    if saved == current:
        return
    if saved is None:
        import warnings

        warnings.warn(f"{where} predates the perception digest: that it read these encoder and index files cannot be "
                      f"checked (the shipped encoder changed on 2026-12-15; bbhgg/perception/assets/PROVENANCE.md "
                      f"says how to get the one before)", stacklevel=2)
        return
    diff = ", ".join(f"{k} {str(saved.get(k))[:12]}..., now {str((current or {}).get(k))[:12]}..."
                     for k in sorted(set(saved) | set(current or {})) if saved.get(k) != (current or {}).get(k))
    raise ValueError(f"{where} was made with other perception files ({diff}); point method.encoder / "
                     f"method.index_dir at the files it used, or use another run_dir")


def _perception(cfg: ExperimentConfig, device=None) -> list:
    """``pixels -> slot boxes -> object_box / obstacle_boxes / collision`` when the method's boxes come from images."""
    if cfg.method.boxes != "encoder":
        return []
    from bbhgg.transforms import BboxEncoderTransform, SlotsToBoxes

    encoder, index = perception_files(cfg)
    return [BboxEncoderTransform(encoder, device=device), SlotsToBoxes.from_index_file(index)]


def box_heights(task: str) -> dict:
    """``SlotsToBoxes``' ``object_top`` / ``obstacle_tops`` for a task: the puck's and the obstacles' heights.

    Index inference orders the encoder's obstacle slots by slot, not as the env's obstacles, so every obstacle gets
    the task's tallest obstacle height (FetchMovingCom's 5 cm wall is then mapped as 8 cm tall: its far edges move
    in by at most ~0.4 cm, half a pixel; the other tasks' obstacles have one height).

    Examples:
        >>> box_heights("FetchSlideObstacle")
        {'object_top': 0.04, 'obstacle_tops': [0.2]}
    """
    from bbhgg.envs.tasks import TASKS

    spec = TASKS[task]
    top = max((2 * o.half[2] for o in spec.obstacles), default=0.0)
    return {"object_top": round(2 * spec.puck.half_height, 6),
            "obstacle_tops": [round(top, 6)] * len(spec.obstacles)}


def make_task_env(cfg: ExperimentConfig, n_envs: int, seed: int, *, extra=(), first=(),
                  nthread: int | None = None, device: torch.device | str | None = None) -> EnvBase:
    """The task env with the method's transforms, ``first`` ones before them and ``extra`` ones after.

    In order: ``first`` (e.g. :class:`~bbhgg.transforms.AssignedStartGoal`), the perception (``boxes=encoder``: the
    BboxEncoder on the env's ``pixels``, then the slots mapped to the simulator's box keys and ``collision``, which
    it overwrites), the state extension, the collision reward, then ``extra``.

    ``device`` (e.g. ``"cuda"``): where the BboxEncoder runs; the simulation, the renderer and the env's outputs
    stay on the CPU (None: the encoder on the CPU too).
    """
    base = make_env(cfg.task.name, n_envs, seed=seed, from_pixels=cfg.method.boxes == "encoder", nthread=nthread)
    transforms = list(first) + _perception(cfg, device) + _extensions(cfg, base) + list(extra)
    if not transforms:
        return TransformedEnv(base)
    return TransformedEnv(base, Compose(*transforms))


class WorkerEnvFactory:
    """Builds one collector worker's envs (in the worker process): ``n_envs`` simulations with the method's
    transforms, after an :class:`~bbhgg.transforms.AssignedStartGoal` that reads rows ``offset ..`` of the
    learner's :class:`~bbhgg.transforms.AssignmentTable` (how HGG's goals reach the worker). One MuJoCo thread per worker.

    Args:
        cfg: the run's config.
        n_envs: simulations in this worker.
        seed: this worker's env seed.
        table_path: the :class:`~bbhgg.transforms.AssignmentTable` file.
        n_total: the table's rows (all workers' envs).
        offset: this worker's first row.
    """

    def __init__(self, cfg: ExperimentConfig, n_envs: int, seed: int, table_path: str, n_total: int,
                 offset: int) -> None:
        self.cfg, self.n_envs, self.seed = cfg, int(n_envs), int(seed)
        self.table_path, self.n_total, self.offset = str(table_path), int(n_total), int(offset)

    def __call__(self) -> EnvBase:
        from bbhgg.transforms import AssignedStartGoal

        return make_task_env(self.cfg, self.n_envs, self.seed, nthread=1,
                             first=[AssignedStartGoal(self.table_path, self.n_total, self.offset, reseed_torch=True)])


def reward_fn(cfg: ExperimentConfig, distance_threshold: float):
    """HER's reward for relabelled transitions: the goal reward, with eta on stored collisions if the method has it."""
    if cfg.method.eta < -1:
        from bbhgg.transforms import CollisionPenaltyReward

        return CollisionPenaltyReward(eta=cfg.method.eta, distance_threshold=distance_threshold).reward_fn
    return goal_reward(distance_threshold)


def make_agent(cfg: ExperimentConfig, env: EnvBase) -> Agent:
    keys = policy_keys(cfg)
    spec = env.observation_spec
    normalizer = InputNormalizer(keys, [spec[k].shape[-1] for k in keys])
    policy, actor, critic = make_actor_critic(normalizer, env.action_spec.shape[-1], hidden=cfg.hidden, depth=cfg.depth)
    q_min = min(cfg.method.final_eta, -1.0) / (1.0 - cfg.gamma) if cfg.q_min is None else cfg.q_min
    bounds = (float(env.action_spec.space.low.min()), float(env.action_spec.space.high.max()))
    loss = LEARNERS[cfg.learner.name].make_loss(cfg.learner, actor, critic, normalizer, gamma=cfg.gamma,
                                                action_l2=cfg.action_l2, q_min=q_min, q_max=0.0, bounds=bounds)
    return Agent(normalizer, policy, actor, critic, loss)


def make_acting_policy(policy: torch.nn.Module, device: torch.device, workers: int = 1):
    """The policy that acts in the envs, and how it follows the learner: ``(acting, sync)``.

    On the CPU the learner's own ``policy`` acts (``sync`` does nothing). With the learner elsewhere (``device``
    a GPU) it is a :class:`~bbhgg.modules.PolicyOnDevice` over the learner's modules (actions back on the CPU),
    or, for collector workers (``workers > 1``), a CPU copy that ``sync()`` refreshes after every cycle.

    Examples:
        >>> import torch
        >>> from bbhgg.modules import InputNormalizer, make_actor_critic
        >>> policy, _, _ = make_actor_critic(InputNormalizer(["observation"], [4]), 2)
        >>> acting, sync = make_acting_policy(policy, torch.device("cpu"))
        >>> acting is policy
        True
    """
    from bbhgg.modules import PolicyOnDevice
    from bbhgg.train.update import sync_module

    if device.type == "cpu":
        return policy, lambda: None
    if workers > 1:
        import copy

        acting = copy.deepcopy(policy).to("cpu")
        return acting, lambda: sync_module(policy, acting)
    return PolicyOnDevice(policy, device), lambda: None


def make_exploration(policy: torch.nn.Module, action_spec, sigma: float, eps: float):
    """HER's exploration (paper Sec. V-A): ``policy``'s action plus Gaussian noise of std ``sigma``, replaced by a
    uniform random action with probability ``eps`` (TorchRL's ``AdditiveGaussianModule`` and ``EGreedyModule``).
    ``action_spec``: per env (unbatched), so the same modules act in envs of any batch size."""
    from tensordict.nn import TensorDictSequential
    from torchrl.modules import AdditiveGaussianModule, EGreedyModule

    return TensorDictSequential(policy, AdditiveGaussianModule(action_spec, sigma_init=sigma, sigma_end=sigma),
                                EGreedyModule(action_spec, eps_init=eps, eps_end=eps))


def penalty_holders(env: EnvBase, her_reward) -> list:
    """What holds the collision penalty eta in a run: the env's
    :class:`~bbhgg.transforms.CollisionPenaltyReward` transforms and HER's reward (:func:`reward_fn`) when it is
    one's ``reward_fn``; a :class:`~bbhgg.train.schedules.PenaltyHolders` sets them per cycle."""
    from bbhgg.transforms import CollisionPenaltyReward

    holders = [t for t in env.transform.modules() if isinstance(t, CollisionPenaltyReward)]
    her = getattr(her_reward, "__self__", None)
    return holders + ([her] if isinstance(her, CollisionPenaltyReward) else [])


def replay_keys(cfg: ExperimentConfig) -> list:
    """The keys of a collected batch the replay buffer stores: the policy's inputs, ``achieved_goal``, ``action``,
    ``collision``, their ``next`` values and the ``next`` reward and done flags (never pixels)."""
    stored = sorted(set(policy_keys(cfg)) | {"achieved_goal", "action", "collision"})
    return [*stored, ("next", "reward"), ("next", "done"), ("next", "terminated"),
            *[("next", k) for k in stored if k != "action"]]


def make_distance(cfg: ExperimentConfig, env: EnvBase, *, seed: int = 0):
    """HGG's distance: Euclidean, or a 2-D graph over the table with obstacles from the method's source.

    ``graph_obstacles="reset"`` (G-HGG): the obstacles where they are at a reset, assumed static.
    ``graph_obstacles="regions"`` (Real / Bbox-HGG): the region each obstacle always occupies over
    ``regions_episodes`` random-action rollouts (eq. 11-12); an obstacle that travels farther than its width
    leaves no region. The boxes are the simulator's, or (``boxes=encoder``, Bbox-HGG) the encoder's obstacle
    slots mapped to metres.
    """
    from bbhgg.graph import EuclideanDistance, GridDistance, always_occupied_regions

    m = cfg.method
    if m.distance == "euclidean":
        return EuclideanDistance()
    base = env.base_env if hasattr(env, "base_env") else env
    task = base.task
    if m.graph_obstacles == "reset":
        boxes, present = base.reset()["obstacle_boxes"][0], None
    elif m.boxes == "encoder":
        from bbhgg.pipeline.index_inference import encoder_obstacle_regions

        encoder, index = perception_files(cfg)
        regions = encoder_obstacle_regions(task.name, encoder, index, episodes=m.regions_episodes, steps=m.regions_steps,
                                           seed=seed + 777)
        boxes, present = regions.boxes, regions.present
    else:
        probe = make_env(task.name, m.regions_episodes, seed=seed + 777)
        td = probe.rollout(m.regions_steps, auto_reset=True, break_when_any_done=False)
        seen = torch.cat([td["obstacle_boxes"][:, :1], td["next", "obstacle_boxes"]], dim=1)  # [E, T+1, n, 4]
        regions = always_occupied_regions(seen)
        boxes, present = regions.boxes, regions.present
        probe.close()
    return GridDistance(task.table_centre[:2], task.table_half[:2], boxes, present=present, grid_size=m.graph_grid)


@dataclass
class RestoredRun:
    """A run's checkpoint rebuilt for test episodes (:func:`restore_run`)."""
    cfg: ExperimentConfig
    env: EnvBase
    agent: Agent
    state: dict
    folder: Path
    actor: str = "live"             # the actor agent.policy acts with: "live", or "average" (the actor's average)


#: Which actor :func:`restore_run` puts in the agent's policy.
ACTORS = ("tested", "live", "average")


def restore_run(run_dir: str | Path, tag: str = "best", n_envs: int = 100, seed: int = 0,
                actor: str = "tested") -> RestoredRun:
    """A run folder's config and checkpoint ``tag`` as ``n_envs`` test envs (seeded ``seed``) and an agent with the
    checkpoint's weights: what the evaluation and diagnosis recipes start from.

    ``actor``: ``"tested"`` (the default) the actor the checkpoint's test measured (the average of the actor for a
    ``best_average`` / ``reached_average`` checkpoint, ``"tested": "average"``; else the live one), ``"live"`` the
    live actor, ``"average"`` the run's average of the actor (a run with ``average_cycles`` > 0). The average goes
    into ``agent.actor`` (so into the loss's actor too); the critic and the targets stay the checkpoint's.

    Raises:
        CheckpointError: no readable checkpoint ``tag`` in ``run_dir``; ``actor="average"`` and the checkpoint has
            no average of the actor.
        ValueError: a missing, unreadable or invalid ``config.json`` (one line); the checkpoint was made with other
            encoder or index files (:func:`check_perception_digest`); an unknown ``actor``.
    """
    if actor not in ACTORS:
        raise ValueError(f"actor must be one of {', '.join(ACTORS)}, got {actor!r}")
    run_dir = Path(run_dir)
    try:
        text = (run_dir / "config.json").read_text()
    except OSError as e:
        raise ValueError(f"{run_dir / 'config.json'} cannot be read: {e.strerror or e}") from None
    try:
        saved = json.loads(text)
    except ValueError as e:
        raise ValueError(f"{run_dir / 'config.json'} is not valid JSON ({e})") from None
    try:
        cfg = parse_config(upgrade_saved(saved))   # a run folder of an older version: in today's fields
    except ValueError as e:
        raise ValueError(f"{run_dir / 'config.json'} is not a valid config: {e}") from None
    if "/" in tag or tag in ("", ".", ".."):
        raise CheckpointError(f"tag must name a pointer (best, latest, reached) or a checkpoint folder of the run, "
                              f"got {tag!r}")
    state, folder = load_checkpoint(run_dir, tag)
    check_perception_digest(state.get("perception"), perception_digest(cfg), folder)
    env = make_task_env(cfg, n_envs, seed)
    agent = make_agent(cfg, env)
    agent.loss.load_state_dict(state["loss"])
    use = state.get("tested", "live") if actor == "tested" else actor
    if use == "average":
        if not isinstance(state.get("actor_average"), dict) or "actor" not in state["actor_average"]:
            raise CheckpointError(f"{folder} holds no average of the actor (its run kept none: average_cycles=0)")
        try:
            agent.actor.load_state_dict(state["actor_average"]["actor"])
        except (RuntimeError, KeyError) as e:
            raise CheckpointError(f"{folder}: the average of the actor does not fit the actor: {e}") from None
    elif use != "live":
        raise CheckpointError(f"{folder} says it tested the {use!r} actor, which this version does not know")
    return RestoredRun(cfg, env, agent, state, folder, actor=use)
