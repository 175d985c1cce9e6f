"""Typed configs of a training run: one dataclass per hydra group (task, method, experiment).

The hydra YAML tree under ``recipes/conf`` mirrors these classes (``task/``, ``method/``, ``experiment/``);
:func:`parse_config` turns the composed hydra config into them and rejects what cannot run, with a clear
message, before anything is built.
"""
from __future__ import annotations

import math
import types
import typing
from dataclasses import asdict, dataclass, field, fields, is_dataclass
from typing import Any, Optional, Union

from bbhgg.envs.tasks import TASKS
from bbhgg.train.learner import LEARNERS, LearnerConfig

__all__ = ["TaskConfig", "MethodConfig", "ExperimentConfig", "LearnerConfig", "ConfigError", "parse_config",
           "fingerprints_match", "upgrade_saved", "resolve_device", "register_configs", "METHODS", "DISTANCES", "RANGES"]

METHODS = ("her", "hgg", "ghgg", "real", "bbox_hgg")
DISTANCES = ("euclidean", "graph")
GRAPH_OBSTACLES = ("reset", "regions")
BOX_SOURCES = ("simulator", "encoder")


@dataclass
class TaskConfig:
    """Which task and how long (paper Table II epochs)."""

    name: str = "FetchPush"
    epochs: int = 10


@dataclass
class MethodConfig:
    """What the method switches on (docs/design.md, "Methods")."""

    name: str = "her"
    hgg: bool = False                 # HGG matching for exploration goals
    distance: str = "euclidean"       # HGG distance: euclidean | graph
    graph_grid: int = 100             # graph distance: grid vertices per axis
    graph_obstacles: str = "reset"    # the graph's obstacles: reset (G-HGG, static at reset) | regions (eq. 11-12)
    regions_episodes: int = 5         # random-action rollouts that estimate the always-occupied regions
    regions_steps: int = 50
    state_extension: bool = False     # obstacle_features (eq. 13) as policy inputs
    max_obstacle_distance: Optional[float] = None  # state extension: cap of its distances, metres (None: uncapped, as
                                      # the paper); an unseen puck's ~140 m sentinel otherwise blows up their
                                      # normalisation (ObstacleStateExtension max_distance; not in the paper)
    hgg_c: float = 3.0
    hgg_lipschitz: float = 5.0
    hgg_pool: int = 1000
    hgg_noise: float = 0.05
    hgg_stop: float = 0.3
    eta: float = -1.0                 # collision penalty of eq. 14; -1 = no reward extension
    eta_warmup_cycles: int = 0        # the penalty is -1 for this many cycles, then eta (not in the paper); unlike
                                      # eta = -1 (no transform) a collision step at the goal still costs -1, not 0
    eta_after_hgg_stop: Optional[int] = None  # with HGG: the penalty also waits until HGG's curriculum has been
                                      # stopped for this many cycles (None: no such wait; not in the paper)
    eta_ramp_cycles: int = 0          # once on, the penalty goes linearly from -1 to eta over this many cycles
                                      # (0: a step to eta; not in the paper)
    eta_final: Optional[float] = None    # a second, harsher penalty (<= eta): a step from eta to this once the penalty has
                                      # been at eta for eta_final_after cycles (None: eta to the end; not in the paper)
    eta_final_after: int = 0
    boxes: str = "simulator"          # where object_box / obstacle_boxes come from: simulator | encoder (pixels)
    encoder: Optional[str] = None        # boxes=encoder: a recipes/train_bbox_encoder.py output; None: the shipped one
    index_dir: Optional[str] = None      # boxes=encoder: recipes/index_inference.py's <task>.json files for that encoder;
                                      # None: the shipped ones (only with the shipped encoder)

    @property
    def final_eta(self) -> float:
        """The harshest penalty the schedule reaches (``eta_final`` if set, else ``eta``; <= eta <= -1).

        Examples:
            >>> MethodConfig(eta=-2.0, eta_final=-5.0).final_eta, MethodConfig(eta=-3.0).final_eta
            (-5.0, -3.0)
        """
        return float(self.eta if self.eta_final is None else self.eta_final)


@dataclass
class ExperimentConfig:
    """The schedule, the learner and the run folder: the defaults of every run (``recipes/conf/train.yaml`` restates
    none of them; a benchmark config, ``recipes/conf/benchmark/<Task>.yaml``, holds what one result changes)."""

    task: TaskConfig = field(default_factory=TaskConfig)
    method: MethodConfig = field(default_factory=MethodConfig)
    learner: LearnerConfig = field(default_factory=LearnerConfig)   # ddpg (the paper's) | td3; lr_actor, lr_critic, tau
    seed: int = 0
    cycles: int = 20                  # per epoch
    max_cycles: Optional[int] = None  # stop after this many cycles in all, before task.epochs x cycles (None: run
                                      # those); a later start with a larger value resumes the same run
    episodes: int = 50                # per cycle (= parallel envs)
    updates_per_episode: int = 20
    batch_size: int = 256
    gamma: float = 0.98
    q_min: Optional[float] = None     # lower target-Q (and HGG V) clip; None: min(eta, -1) / (1 - gamma); the
                                      # authors' code clipped at -1 / (1 - gamma) = -50 whatever eta
    action_l2: float = 1.0
    hidden: int = 256
    depth: int = 3
    buffer_episodes: int = 10_000
    energy: bool = True
    energy_uniform: float = 0.0       # uniform share of the energy's episode draws (bbhgg.train.schedules.EnergyShare;
                                      # 0: the original prioritisation; not in the paper)
    energy_uniform_below: float = 0.0  # > 0: that share only from the cycle after the new episodes were drawn below
                                       # this ratio of their buffer share (a parked policy's), then for good
    her_ratio: float = 0.8
    warmup_steps: int = 10_000
    explore_eps: float = 0.3
    explore_sigma: float = 0.2
    average_cycles: float = 0.0       # > 0: also test (and checkpoint, best_average) an exponential average of the
                                      # actor over about this many cycles (bbhgg.train.averaging; training unchanged)
    eval_episodes: int = 100
    eval_every: int = 1               # test every this many cycles (and after the last one)
    eval_async: bool = False          # run the tests in a worker process while the learner goes on (AsyncTester)
    threads: int = 2
    collector_workers: int = 1        # 1: the batched env in this process; k > 1: TorchRL MultiSyncCollector, k processes
    device: str = "cpu"               # networks, replay storage and updates: cpu | cuda[:k] | auto; envs stay on the CPU
    run_dir: str = "runs/default"
    logger: str = "csv"               # csv | tensorboard | wandb | mlflow (bbhgg.train.loggers; the CSV is always written)
    resume: bool = True
    overwrite: bool = False           # resume=false into a folder that holds a run: move that run aside to
                                      # <run_dir>.old-<UTC time> and start afresh (else such a start is refused)
    save_replay: bool = True
    keep_best: int = 5                # "best" checkpoints kept (the newest; ~6 MB each, no replay buffer)
    fork_from: Optional[str] = None   # start a new run_dir from another run's checkpoint (a run folder: its latest,
                                      # or one checkpoint folder), with this config; ignored once run_dir has its own

    @property
    def total_cycles(self) -> int:
        """The run's budget in cycles: ``task.epochs x cycles``, or ``max_cycles`` where that is fewer."""
        return budget_cycles(self.task.epochs, self.cycles, self.max_cycles)

    def to_dict(self) -> dict:
        return asdict(self)

    def fingerprint(self) -> dict:
        """What a checkpoint must agree on to be resumed (the schedule may be extended)."""
        d = self.to_dict()
        for k in EXECUTION:
            d.pop(k)
        d["task"].pop("epochs")
        return _without_unused(d)


def budget_cycles(epochs: int | None, cycles: int, max_cycles: int | None) -> int | None:
    """A run's budget in cycles (:attr:`ExperimentConfig.total_cycles`): ``epochs x cycles``, or ``max_cycles``
    where that is fewer; from a saved config that may lack either (None: unknown; both unknown: None).

    Examples:
        >>> budget_cycles(30, 20, 152), budget_cycles(30, 20, None), budget_cycles(None, 20, 152), budget_cycles(None, 20, None)
        (152, 600, 152, None)
    """
    full = None if epochs is None else int(epochs) * int(cycles)
    if max_cycles is None:
        return full
    return int(max_cycles) if full is None else min(full, int(max_cycles))


#: the execution settings: how a run is carried out, not what it learns (not in the fingerprint)
EXECUTION = ("run_dir", "logger", "resume", "overwrite", "threads", "device", "collector_workers", "eval_episodes",
             "eval_every", "eval_async", "save_replay", "keep_best", "fork_from", "max_cycles")


def register_configs() -> None:
    """Register the dataclasses' defaults with hydra's ConfigStore as the base of ``recipes/conf/train.yaml``
    (``train_schema``), so the dataclasses are the one source of defaults and every YAML group (task, method,
    learner, experiment, benchmark) holds only what it changes.

    Examples:
        >>> register_configs()
        >>> from hydra.core.config_store import ConfigStore
        >>> "train_schema.yaml" in ConfigStore.instance().repo
        True
    """
    from hydra.core.config_store import ConfigStore
    from omegaconf import OmegaConf

    # the dataclasses' values, untyped: hydra still refuses unknown keys (struct mode), and a value of the wrong
    # type reaches parse_config, which answers it in one line (a typed node would fail inside hydra's merge)
    ConfigStore.instance().store(name="train_schema", node=OmegaConf.create(asdict(ExperimentConfig())))


def resolve_device(device: str):
    """``"auto"`` -> CUDA when it is there, else the CPU; ``"cuda"`` without CUDA is an error, not a fallback.

    Examples:
        >>> resolve_device("cpu")
        device(type='cpu')
    """
    import torch

    if device == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if device.startswith("cuda") and not torch.cuda.is_available():
        raise ValueError(f"device={device!r} but torch sees no CUDA device (use device=auto or cpu)")
    return torch.device(device)


def _without_unused(fingerprint: dict) -> dict:
    """A fingerprint without the fields its method does not read (the encoder files of a simulator-box method)."""
    method = dict(fingerprint.get("method", {}))
    if method.get("boxes", "simulator") != "encoder":
        method.pop("encoder", None)
        method.pop("index_dir", None)
    return {**fingerprint, "method": method} if "method" in fingerprint else fingerprint


# Knobs removed from the configs (git history keeps them), at the value that made them inert: a run folder written
# before they went is resumable only if it left them there (else it trained something these configs cannot say).
_REMOVED = {"max_cycles_after_hgg_stop": None, "energy_uniform_at_full_eta": False,
            "best_at_final_eta": False, "reach_line": None, "stop_at_reach": False}
_REMOVED_METHOD = {"hgg_value_weight": None, "hold_unseen": False, "box_heights": False,
                   "simulator_collision": False, "simulator_puck": False}


def upgrade_saved(saved: dict, *, strict: bool = True) -> dict:
    """A config or fingerprint saved by an older version (a run folder's ``config.json``, a checkpoint's
    ``config``) in today's fields: the learner's rates moved into ``learner``, the removed knobs dropped where they
    held their inert value.

    Args:
        saved: the saved config.
        strict (bool): refuse a removed knob that was set (the default: to resume or rebuild a run); False keeps
            it, for describing what an archived run did (``recipes/archive_runs.py``).

    Raises:
        ConfigError: ``strict`` and it set a removed knob (that run trained something today's configs cannot say).

    Examples:
        >>> upgrade_saved({"seed": 1, "lr_actor": 1e-4, "stop_at_reach": False})
        {'seed': 1, 'learner': {'lr_actor': 0.0001}}
    """
    if not isinstance(saved, dict):
        raise ConfigError(f"a config is a mapping, got {type(saved).__name__}")
    d = dict(saved)
    for k, inert in _REMOVED.items():
        if k in d and d[k] != inert and strict:
            raise ConfigError(f"{k} was removed from the configs (git history keeps it); this run set it")
        if k in d and d[k] == inert:
            del d[k]
    if isinstance(d.get("method"), dict):
        d["method"] = dict(d["method"])
        for k, inert in _REMOVED_METHOD.items():
            if k in d["method"] and d["method"][k] != inert and strict:
                raise ConfigError(f"method.{k} was removed from the configs (git history keeps it); this run set it")
            if k in d["method"] and d["method"][k] == inert:
                del d["method"][k]
    if "learner" not in d and any(k in d for k in ("lr_actor", "lr_critic", "tau")):
        d["learner"] = {k: d.pop(k) for k in ("lr_actor", "lr_critic", "tau") if k in d}
    return d


def fingerprints_match(saved: dict, current: dict) -> bool:
    """Does a checkpoint's fingerprint agree with this run's? Fields added to the configs after the checkpoint
    was written count as agreeing when this run leaves them at their defaults (older runs stay resumable), and so
    do knobs removed since, where the checkpoint left them inert.

    Examples:
        >>> cfg = parse_config({"method": {"name": "real"}})
        >>> old = cfg.fingerprint(); del old["method"]["eta_warmup_cycles"]
        >>> fingerprints_match(old, cfg.fingerprint())
        True
        >>> fingerprints_match({**cfg.fingerprint(), "stop_at_reach": True}, cfg.fingerprint())   # a removed knob
        False
    """
    try:
        saved = upgrade_saved(saved)
    except ConfigError:
        return False
    saved, current = _without_unused(saved), _without_unused(current)
    defaults = ExperimentConfig().fingerprint()
    defaults["method"] = asdict(MethodConfig())
    if set(saved) - set(current):
        return False
    for key, value in current.items():
        if isinstance(value, dict):
            old = saved.get(key, {})
            if not isinstance(old, dict) or set(old) - set(value):
                return False
            for k, v in value.items():
                if (old[k] if k in old else defaults.get(key, {}).get(k, object())) != v:
                    return False
        elif (saved[key] if key in saved else defaults.get(key, object())) != value:
            return False
    return True


class ConfigError(ValueError):
    """A config that cannot run; its message is one line naming the field (what ``recipes/train.py`` prints)."""


# The range of every numeric field that has one (a null stays allowed where the annotation is Optional), and
# "nonblank" for a string that must say something. Declared once here: parse_config checks every field of the
# four dataclasses by its annotation (type) and by this table (range); a test checks every key names a field.
# An interval is "(lo, hi)" / "[lo, hi]" with open or closed ends; a note in the second slot says why.
RANGES: dict[str, str | tuple[str, str]] = {
    "seed": "[0, inf)", "cycles": "(0, inf)", "max_cycles": "(0, inf)",
    "episodes": "(0, inf)", "updates_per_episode": "(0, inf)", "batch_size": "(0, inf)",
    "gamma": ("(0, 1)", "the discount; q_min's default is eta / (1 - gamma)"),
    "q_min": ("(-inf, 0)", "the target-Q clip is [q_min, 0]"),
    "learner.name": "nonblank", "learner.lr_actor": "(0, inf)", "learner.lr_critic": "(0, inf)",
    "learner.tau": ("(0, 1]", "the soft target update's weight"), "learner.policy_delay": "(0, inf)",
    "learner.policy_noise": "[0, inf)", "learner.noise_clip": "[0, inf)", "learner.critics": "(0, inf)",
    "learner.precision": "nonblank",
    "action_l2": "[0, inf)", "hidden": "(0, inf)", "depth": "(0, inf)", "buffer_episodes": "(0, inf)",
    "her_ratio": "[0, 1]", "warmup_steps": "[0, inf)", "energy_uniform": "[0, 1]", "energy_uniform_below": "[0, inf)",
    "explore_eps": "[0, 1]", "explore_sigma": "[0, inf)", "average_cycles": "[0, inf)", "eval_episodes": "(0, inf)", "eval_every": "(0, inf)",
    "threads": "(0, inf)", "collector_workers": "(0, inf)", "keep_best": "(0, inf)", "run_dir": "nonblank",
    "fork_from": "nonblank", "device": "nonblank",
    "task.name": "nonblank", "task.epochs": "(0, inf)",
    "method.name": "nonblank", "method.graph_grid": "[2, inf)", "method.regions_episodes": "(0, inf)",
    "method.regions_steps": "(0, inf)", "method.max_obstacle_distance": "(0, inf)", "method.hgg_c": "[0, inf)",
    "method.hgg_lipschitz": "(0, inf)", "method.hgg_pool": "(0, inf)",
    "method.hgg_noise": "[0, inf)",
    "method.hgg_stop": ("[-1, 1]", "a share of the goals; below 0: stop at the first matched cycle, 1: never"),
    "method.eta": ("(-inf, -1]", "a penalty at least as bad as a step away from the goal"),
    "method.eta_warmup_cycles": "[0, inf)", "method.eta_after_hgg_stop": "[0, inf)",
    "method.eta_ramp_cycles": "[0, inf)",
    "method.eta_final": ("(-inf, -1]", "a penalty at least as bad as a step away from the goal"),
    "method.eta_final_after": "[0, inf)",
}


def _type_name(tp) -> str:
    args = typing.get_args(tp)
    if typing.get_origin(tp) in (Union, types.UnionType):
        names = [_type_name(a) for a in args if a is not type(None)]
        return " or ".join(names) + (" or null" if type(None) in args else "")
    if typing.get_origin(tp) is list:
        plural = {bool: "bools", int: "ints", float: "numbers", str: "strings"}
        return f"a list of {plural.get(args[0], _type_name(args[0]))}" if args else "a list"
    return {bool: "a bool", int: "an int", float: "a number", str: "a string"}.get(tp, getattr(tp, "__name__", str(tp)))


def _coerce(tp, value):
    """``value`` as a ``tp`` (an int is a float, a tuple a list), or ``TypeError`` where it is not one."""
    origin, args = typing.get_origin(tp), typing.get_args(tp)
    if origin in (Union, types.UnionType):
        if value is None and type(None) in args:
            return None
        for a in args:
            if a is not type(None):
                try:
                    return _coerce(a, value)
                except TypeError:
                    pass
        raise TypeError
    if origin is list:
        if not isinstance(value, (list, tuple)):
            raise TypeError
        return [_coerce(args[0], v) for v in value] if args else list(value)
    if tp is bool:
        if isinstance(value, bool):
            return value
    elif tp is int:
        if isinstance(value, int) and not isinstance(value, bool):
            return value
    elif tp is float:
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            return float(value)
    elif tp is str:
        if isinstance(value, str):
            return value
    elif tp is Any:
        return value
    raise TypeError


def _interval(spec: str) -> tuple[float, float, bool, bool]:
    lo, hi = (float(x) for x in spec[1:-1].split(","))
    return lo, hi, spec[0] == "(", spec[-1] == ")"


def _range_message(spec: str) -> str:
    lo, hi, lo_open, hi_open = _interval(spec)
    if hi == math.inf and lo == 0:
        return "must be positive" if lo_open else "must be >= 0"
    if hi == math.inf:
        return f"must be {'>' if lo_open else '>='} {lo:g}"
    if lo == -math.inf:
        return "must be negative" if hi == 0 and hi_open else f"must be {'<' if hi_open else '<='} {hi:g}"
    return f"must be in {spec}"


def _check_range(name: str, value, rule) -> None:
    spec, note = (rule, "") if isinstance(rule, str) else rule
    note = f" ({note})" if note else ""
    if spec == "nonblank":
        if isinstance(value, str) and not value.strip():
            raise ConfigError(f"{name} must not be empty or blank{note}, got {value!r}")
        return
    if isinstance(value, float) and not math.isfinite(value):
        raise ConfigError(f"{name} {_range_message(spec)} and finite{note}, got {value}")
    lo, hi, lo_open, hi_open = _interval(spec)
    if value < lo or value > hi or (lo_open and value == lo) or (hi_open and value == hi):
        raise ConfigError(f"{name} {_range_message(spec)}{note}, got {value!r}")


def _build(cls, values: Any, prefix: str = ""):
    """``cls(**values)`` with every field checked by its annotation's type and its :data:`RANGES` rule."""
    if not isinstance(values, dict):
        raise ConfigError(f"{prefix.rstrip('.') or cls.__name__} must be a mapping of fields, got {values!r}")
    known = {f.name for f in fields(cls)}
    unknown = set(values) - known
    if unknown:
        raise ConfigError(f"unknown {cls.__name__} keys: {sorted(unknown)}; known: {sorted(known)}")
    hints = typing.get_type_hints(cls)
    checked = {}
    for name, value in values.items():
        tp = hints[name]
        if is_dataclass(tp):                # a nested config (task, method): built by the caller
            checked[name] = value
            continue
        try:
            value = _coerce(tp, value)
        except TypeError:
            raise ConfigError(f"{prefix}{name} must be {_type_name(tp)}, got {value!r} "
                              f"({type(value).__name__})") from None
        rule = RANGES.get(prefix + name)
        if rule is not None and value is not None:
            _check_range(prefix + name, value, rule)
        checked[name] = value
    try:
        return cls(**checked)
    except ValueError as e:                 # a check of the dataclass's own (LearnerConfig): one line still
        raise ConfigError(f"{prefix}{e}" if prefix else str(e)) from None


def parse_config(cfg: Any) -> ExperimentConfig:
    """A composed hydra/OmegaConf config (or a plain dict) -> a validated :class:`ExperimentConfig`.

    Every field is checked against its annotation (an int where an int is due, not a bool; an int is a float)
    and against its range in :data:`RANGES`, then the fields against each other; each refusal is one line.

    Raises:
        ConfigError: (a ``ValueError``) a field of the wrong type or out of its range, an unknown key, method,
            task or distance, or fields that contradict each other.

    Examples:
        >>> parse_config({"task": {"name": "FetchPush", "epochs": 1}, "method": {"name": "hgg", "hgg": True}}).method.hgg
        True
        >>> parse_config({"gamma": 1})
        Traceback (most recent call last):
        ...
        bbhgg.train.config.ConfigError: gamma must be in (0, 1) (the discount; q_min's default is eta / (1 - gamma)), got 1.0
        >>> parse_config({"seed": 1.5})
        Traceback (most recent call last):
        ...
        bbhgg.train.config.ConfigError: seed must be an int, got 1.5 (float)
    """
    try:
        from omegaconf import OmegaConf

        if OmegaConf.is_config(cfg):
            cfg = OmegaConf.to_container(cfg, resolve=True)
    except ImportError:  # pragma: no cover
        pass
    if not isinstance(cfg, dict):
        raise ConfigError(f"a config is a mapping of fields, got {type(cfg).__name__}")
    cfg = {k: v for k, v in dict(cfg).items() if k != "hydra"}
    task = _build(TaskConfig, cfg.pop("task", {}) or {}, "task.")
    method = _build(MethodConfig, cfg.pop("method", {}) or {}, "method.")
    learner = cfg.pop("learner", {}) or {}
    if isinstance(learner, dict) and learner.get("name", "ddpg") not in LEARNERS:
        raise ConfigError(f"unknown learner {learner.get('name')!r}; known: {', '.join(LEARNERS)}")
    learner = _build(LearnerConfig, learner, "learner.")
    exp = _build(ExperimentConfig, {**cfg, "task": task, "method": method, "learner": learner})
    if task.name not in TASKS:
        raise ConfigError(f"unknown task {task.name!r}; known tasks: {', '.join(TASKS)}")
    if method.name not in METHODS:
        raise ConfigError(f"unknown method {method.name!r}; known methods: {', '.join(METHODS)}")
    if method.distance not in DISTANCES:
        raise ConfigError(f"unknown distance {method.distance!r}; known: {', '.join(DISTANCES)}")
    if method.boxes not in BOX_SOURCES:
        raise ConfigError(f"unknown boxes source {method.boxes!r}; known: {', '.join(BOX_SOURCES)}")
    from bbhgg.train.loggers import LOGGERS

    if exp.logger not in LOGGERS:
        raise ConfigError(f"unknown logger {exp.logger!r}; known: {', '.join(LOGGERS)}")
    if method.max_obstacle_distance is not None:
        if not method.state_extension:
            raise ConfigError("method.max_obstacle_distance caps the state extension's distances: it needs "
                              "method.state_extension=true")
    if method.graph_obstacles not in GRAPH_OBSTACLES:
        raise ConfigError(f"unknown graph_obstacles {method.graph_obstacles!r}; known: {', '.join(GRAPH_OBSTACLES)}")
    if method.eta_final is not None:
        if method.eta == -1:
            raise ConfigError("method.eta_final needs the penalty transform: set method.eta below -1 as well")
        if method.eta_final > method.eta:
            raise ConfigError(f"method.eta_final must be <= method.eta (a harsher penalty), got {method.eta_final} "
                              f"after {method.eta}")
    if exp.energy_uniform > 0 and not exp.energy:
        raise ConfigError("energy_uniform mixes uniform draws into the energy's: it needs energy=true")
    if exp.energy_uniform_below > 0 and exp.energy_uniform == 0:
        raise ConfigError("energy_uniform_below needs energy_uniform > 0: it says when that share starts")
    if exp.episodes % exp.collector_workers:
        raise ConfigError(f"episodes ({exp.episodes}) must split evenly over collector_workers ({exp.collector_workers})")
    if not (exp.device in ("cpu", "cuda", "auto") or exp.device.startswith("cuda:")):
        raise ConfigError(f"device must be cpu, cuda, cuda:<k> or auto, got {exp.device!r}")
    return exp
