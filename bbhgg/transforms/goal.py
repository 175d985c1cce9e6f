"""Hands exploration goals to envs at reset, through the goal protocol of ``docs/transforms.md``.

The protocol, in one sentence: an env that takes goals declares ``desired_goal`` in its state spec
(``"desired_goal" in env.full_state_spec``) and computes each step's reward and success against the
``desired_goal`` of the step's input tensordict. TorchRL carries a reset's output into the first step's input, so
a transform that replaces ``desired_goal`` in the reset output (:meth:`Transform._reset`) sets the goal of the
episode, in a single env, a ``SerialEnv`` or a ``ParallelEnv``, for any batch shape.
"""
from __future__ import annotations

import math
import multiprocessing
import os
import tempfile
import weakref
from pathlib import Path

import numpy as np
import torch
from tensordict import TensorDictBase
from tensordict.utils import NestedKey
from torchrl.data import Composite, TensorSpec
from torchrl.envs import Transform

from bbhgg.hgg.sampler import HGGSampler

__all__ = ["HGGGoalTransform", "AssignedStartGoal", "AssignmentTable", "GoalProtocolError", "reset_mask"]


class GoalProtocolError(RuntimeError):
    """An env cannot take goals: it has no ``desired_goal`` (the goal key) in its state spec."""


def reset_mask(tensordict: TensorDictBase | None, batch_size: torch.Size) -> torch.Tensor | None:
    """The ``[*batch_size]`` bool mask of the envs a reset resets (None: all), from the root ``"_reset"`` entry.

    Examples:
        >>> from tensordict import TensorDict
        >>> reset_mask(TensorDict({"_reset": torch.tensor([[[True], [False]]])}, [1, 2]), torch.Size([1, 2]))
        tensor([[ True, False]])
        >>> reset_mask(None, torch.Size([3])) is None
        True
    """
    mask = None if tensordict is None else tensordict.get("_reset", None)
    if mask is None:
        return None
    n = math.prod(batch_size)
    if mask.numel() != n:        # e.g. [*B, 1], or a sub-env's flags under the batch
        mask = mask.reshape(n, -1).any(-1)
    return mask.reshape(batch_size).to(torch.bool)


def check_takes_goals(transform: Transform, key: NestedKey) -> None:
    """Raise :class:`GoalProtocolError` unless the env of ``transform`` has ``key`` in its state spec."""
    try:
        parent = transform.parent
    except AttributeError:
        return                                     # not in an env: nothing to check
    if parent is None or key in parent.full_state_spec.keys(True):
        return
    base = getattr(parent, "base_env", parent)
    raise GoalProtocolError(
        f"{type(transform).__name__} writes the goal {key!r} into the reset output, but {type(base).__name__} does "
        f"not take goals: its state spec (env.full_state_spec) has no {key!r}. An env takes goals by declaring "
        f"{key!r} in its state spec and computing each step's reward and success against the {key!r} of the "
        f"step's input tensordict (the goal protocol, docs/transforms.md)")


class HGGGoalTransform(Transform):
    """At every reset, replace the reset envs' ``desired_goal`` with HGG's exploration goals.

    The reset envs' ``(achieved_goal, desired_goal)`` are the target pairs of one matching
    (:meth:`HGGSampler.sample`); the chosen goals replace ``desired_goal`` in the reset output, and the env
    uses them from the first step on (the goal protocol: the env reads its goal from each step's input,
    ``docs/transforms.md``; an env without ``desired_goal`` in its state spec raises
    :class:`GoalProtocolError`). Any batch shape: the batch is flattened for the matching and reshaped back.
    With a partial reset (``"_reset"`` in the reset input, e.g. inside a ``SerialEnv`` / ``ParallelEnv`` or
    after a done), only the reset envs are matched; the goals of the other envs are not touched.

    This composes with a collector: each collector batch of whole episodes starts with one reset, hence one
    matching per cycle. While ``enabled`` is False (e.g. for HER), or once the sampler has stopped, the env's
    own goals pass through. Called on a tensordict (``forward``, e.g. in a replay buffer), it replaces the
    root ``desired_goal`` of every entry the same way.

    ``last_targets`` and ``last_goals`` keep the latest reset's targets and goals ``[K, 3]`` (None when nothing
    was matched), for the stop rule (:meth:`HGGSampler.update_stop`) and for logging.

    Args:
        sampler (HGGSampler): the matching sampler.

    Keyword Args:
        enabled (bool): Defaults to True.
        in_keys (list of NestedKey): ``[achieved_goal, desired_goal]``, the target pairs. Defaults to
            ``["achieved_goal", "desired_goal"]``.
        out_keys (list of NestedKey): the goal written, a state key of the env. Defaults to ``[in_keys[1]]``.

    Examples:
        >>> from bbhgg.envs import make_env
        >>> from bbhgg.hgg import HGGSampler, TrajectoryPool
        >>> from torchrl.envs import TransformedEnv
        >>> sampler = HGGSampler(TrajectoryPool(10), lambda td: torch.zeros(td.shape[0]), noise=0.0)
        >>> env = TransformedEnv(make_env("FetchPush", 2, seed=0), HGGGoalTransform(sampler))
        >>> td = env.reset()  # empty pool: the env's own goals (plus the noise, 0 here)
        >>> torch.equal(td["desired_goal"], env.transform.last_targets)
        True
        >>> td = env.rand_step(td)   # the step's reward is against the step input's desired_goal
        >>> torch.equal(td["next", "desired_goal"], td["desired_goal"])
        True
    """

    def __init__(self, sampler: HGGSampler, *, enabled: bool = True, in_keys: list[NestedKey] | None = None,
                 out_keys: list[NestedKey] | None = None) -> None:
        in_keys = ["achieved_goal", "desired_goal"] if in_keys is None else list(in_keys)
        out_keys = [in_keys[1]] if out_keys is None else list(out_keys)
        if len(in_keys) != 2 or len(out_keys) != 1:
            raise ValueError(f"in_keys must be [achieved_goal, desired_goal] and out_keys one goal key, got "
                             f"{in_keys}, {out_keys}")
        super().__init__(in_keys=in_keys, out_keys=out_keys)
        self.sampler = sampler
        self.enabled = bool(enabled)
        self.last_targets: torch.Tensor | None = None
        self.last_goals: torch.Tensor | None = None
        self._env_checked = False

    def set_container(self, container) -> None:
        self._env_checked = False
        super().set_container(container)

    @property
    def matching(self) -> bool:
        """Does a reset match goals now (``enabled`` and the sampler not stopped)?"""
        return self.enabled and self.sampler.active

    def match(self, init: torch.Tensor, targets: torch.Tensor) -> torch.Tensor:
        """HGG's exploration goals ``[K, 3]`` for the target pairs ``(init, targets)`` ``[K, 3]``, kept in
        ``last_targets`` / ``last_goals``; the targets themselves while not :attr:`matching` (``last_*`` None).
        What a reset does here; a process handing goals to collector workers calls it directly."""
        if not self.matching:
            self.last_targets = self.last_goals = None  # nothing matched at this reset
            return targets
        goals = self.sampler.sample(init, targets).to(targets.dtype)
        self.last_targets, self.last_goals = targets, goals
        return goals

    def _replace(self, td: TensorDictBase, mask: torch.Tensor | None) -> TensorDictBase:
        if not self.matching:
            self.last_targets = self.last_goals = None  # nothing matched at this reset
            return td
        ag_key, dg_key = self.in_keys
        ag, dg = td.get(ag_key), td.get(dg_key)
        batch = td.batch_size
        flat_ag, flat_dg = ag.reshape(-1, ag.shape[-1]), dg.reshape(-1, dg.shape[-1])
        if mask is None:
            rows = None
        else:
            rows = mask.reshape(-1).nonzero().squeeze(-1)
            if rows.numel() == 0:
                return td
        targets = flat_dg if rows is None else flat_dg[rows]
        init = flat_ag if rows is None else flat_ag[rows]
        goals = self.match(init, targets)
        if rows is None:
            goal = goals.clone()
        else:
            goal = flat_dg.clone()
            goal[rows] = goals
        td.set(self.out_keys[0], goal.reshape(*batch, goal.shape[-1]))
        return td

    def _reset(self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase) -> TensorDictBase:
        if not self._env_checked:
            check_takes_goals(self, self.out_keys[0])
            self._env_checked = True
        return self._replace(tensordict_reset, reset_mask(tensordict, tensordict_reset.batch_size))

    def _call(self, next_tensordict: TensorDictBase) -> TensorDictBase:
        return next_tensordict

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        return self._replace(tensordict, None)

    def transform_observation_spec(self, observation_spec: TensorSpec) -> TensorSpec:
        return _goal_spec(self, observation_spec, self.in_keys[1])

    def __repr__(self) -> str:
        return f"{type(self).__name__}(enabled={self.enabled}, in_keys={self.in_keys}, out_keys={self.out_keys})"


def _goal_spec(transform: Transform, observation_spec: TensorSpec, source: NestedKey) -> TensorSpec:
    """The observation spec with the goal out-key (a copy of ``source``'s spec where the env has none)."""
    if not isinstance(observation_spec, Composite):
        return observation_spec
    keys = observation_spec.keys(True)
    missing = [k for k in transform.in_keys if k not in keys]
    if missing:
        raise KeyError(f"{type(transform).__name__} reads {missing}, which the env does not output")
    out = transform.out_keys[0]
    if out not in keys:
        observation_spec[out] = observation_spec[source].clone()
    return observation_spec


def _remove_file(path: str, pid: int) -> None:
    if os.getpid() != pid:      # a forked child's copy of the table: the file is its parent's
        return
    try:
        os.remove(path)
    except FileNotFoundError:
        pass


class AssignmentTable:
    """Starts and goals a learner hands to envs in other processes: a small file-backed shared table.

    Row ``i`` holds ``(active, start x, start y, goal x, goal y, goal z, batch seed)`` for env ``i`` of the whole
    collection (worker ``w``'s envs are rows ``offset_w ..``). The learner :meth:`write` s it before every collection
    batch; :class:`AssignedStartGoal` in each worker reads its rows at reset. The optional batch seed (-1: none)
    lets the workers reseed their env and torch generators for each batch from a seed the learner draws from a
    generator it checkpoints, so a resumed multi-process run draws what an uninterrupted one would. A file (not a
    torch shared tensor) because TorchRL's collectors copy what they send to their workers, which would unshare a
    tensor.

    Args:
        n (int): rows (envs).
        path (str or Path, optional): the file; a fresh temporary file by default, removed by :meth:`close`, or
            when the table is garbage-collected or the process exits normally without it (a killed process
            leaves it behind).

    Examples:
        >>> t = AssignmentTable(2)
        >>> t.write(np.array([[1.2, 0.9], [1.3, 0.9]]), np.array([[1.3, 0.6, 0.42], [1.3, 0.5, 0.42]]))
        >>> AssignmentTable.read(t.path, 2, rows=np.array([1]))
        array([[ 1.  ,  1.3 ,  0.9 ,  1.3 ,  0.5 ,  0.42, -1.  ]])
        >>> t.close()
    """

    COLUMNS = 7

    def __init__(self, n: int, path: str | Path | None = None) -> None:
        if n <= 0:
            raise ValueError(f"n must be positive, got {n}")
        self.n = int(n)
        self._owned = path is None
        if path is None:
            fd, path = tempfile.mkstemp(prefix="bbhgg-assign-", suffix=".f64")
            os.close(fd)
        self.path = str(path)
        self._finalizer = weakref.finalize(self, _remove_file, self.path, os.getpid()) if self._owned else None
        self._table = np.memmap(self.path, dtype=np.float64, mode="w+", shape=(self.n, self.COLUMNS))
        self._table[:, 6] = -1.0

    def write(self, starts, goals, seed: int | None = None) -> None:
        """Assign ``starts`` ``[n, 2]`` and ``goals`` ``[n, 3]`` (numpy or torch) and mark every row active.

        ``seed`` (a non-negative int below 2**53), if given, is the batch seed the workers reseed from."""
        starts = np.asarray(starts.detach().cpu() if isinstance(starts, torch.Tensor) else starts, dtype=np.float64)
        goals = np.asarray(goals.detach().cpu() if isinstance(goals, torch.Tensor) else goals, dtype=np.float64)
        if starts.shape != (self.n, 2) or goals.shape != (self.n, 3):
            raise ValueError(f"expected starts [{self.n}, 2] and goals [{self.n}, 3], got {starts.shape}, {goals.shape}")
        if seed is not None and not 0 <= int(seed) < 2 ** 53:
            raise ValueError(f"seed must be in [0, 2**53), got {seed}")
        self._table[:, 1:3], self._table[:, 3:6] = starts, goals
        self._table[:, 6] = -1.0 if seed is None else float(int(seed))
        self._table[:, 0] = 1.0
        self._table.flush()

    def deactivate(self) -> None:
        """Let the envs keep their own draws."""
        self._table[:, 0] = 0.0
        self._table.flush()

    @staticmethod
    def read(path: str | Path, n: int, rows: np.ndarray) -> np.ndarray:
        """Rows ``[len(rows), 7]`` of the table at ``path`` with ``n`` rows."""
        return np.array(np.memmap(path, dtype=np.float64, mode="r", shape=(n, AssignmentTable.COLUMNS))[rows])

    def close(self) -> None:
        self.__dict__.pop("_table", None)
        if self._finalizer is not None:
            self._finalizer()          # removes an owned file once


class AssignedStartGoal(Transform):
    """At every reset, put each reset env's object at an assigned start and give it an assigned goal.

    The assignments come from an :class:`AssignmentTable` (its file ``path``) that a learner in another process
    fills before each collection batch: this is how HGG's goals reach envs that TorchRL's multi-process
    collectors run in worker processes. The learner draws the target pairs itself
    (:meth:`bbhgg.envs.FetchObstacleEnv.sample_start_goal`), matches them, and writes starts and exploration
    goals; this env's simulation ``i`` (the batch flattened, any batch shape) reads row ``offset + i``. Rows not
    marked active keep the env's own draws.

    Both go through documented tensordict entries, no env method (``docs/transforms.md``):

    * the goal through the goal protocol: the assigned goals replace ``desired_goal`` in the reset output (an
      env without it in its state spec raises :class:`GoalProtocolError`);
    * the start through the reset input: ``object_start`` ``[*B, 2]`` (NaN rows: no assignment) is added to
      the tensordict the base env resets from. :class:`~bbhgg.envs.FetchObstacleEnv` reads it; the reset output
      is checked (the object's ``achieved_goal[..., :2]`` must be at the start), so an env that ignores it
      raises instead of silently keeping its own starts. A table whose starts are NaN assigns goals only.

    Put it first in a ``Compose``: the transforms after it (perception, state extension) see the placed object.

    When the table carries a batch seed, the first full reset that sees a new seed reseeds the base env before
    it resets, through TorchRL's public ``env.set_seed`` with a seed from ``SeedSequence([seed, offset])``.
    With ``reseed_torch=True`` it also reseeds this process's torch generator from the same sequence: the
    exploration noise of TorchRL's exploration modules (``AdditiveGaussianModule``, ``EGreedyModule``) comes from
    torch's global generator, which they take no other generator for. That is a global reseed, so it is
    refused in the main process: only a collector worker process, which runs nothing else, may ask for it.
    Each batch is then a function of the learner's seeds only, which is what makes a resumed multi-process run
    repeat an uninterrupted one.

    Args:
        path (str or Path): the :class:`AssignmentTable` file.
        n_total (int): the table's rows.
        offset (int): the row of this env's first simulation.

    Keyword Args:
        reseed_torch (bool): also reseed the worker process's torch generator at a new batch seed (see above).
            Defaults to False.
        goal_key (NestedKey): the goal written. Defaults to ``"desired_goal"``.
        start_key (NestedKey): the reset-input entry of the starts. Defaults to ``"object_start"``.
        achieved_goal_key (NestedKey): where the start is checked. Defaults to ``"achieved_goal"``.

    Examples:
        >>> from torchrl.envs import TransformedEnv
        >>> from bbhgg.envs import make_env
        >>> table = AssignmentTable(2)
        >>> table.write(np.array([[1.25, 0.90], [1.35, 0.95]]), np.array([[1.30, 0.60, 0.42], [1.28, 0.55, 0.42]]))
        >>> env = TransformedEnv(make_env("FetchMovingObstacle", 2, seed=0), AssignedStartGoal(table.path, 2))
        >>> td = env.reset()
        >>> td["achieved_goal"][:, :2], td["desired_goal"][:, :2]
        (tensor([[1.2500, 0.9000],
                [1.3500, 0.9500]]), tensor([[1.3000, 0.6000],
                [1.2800, 0.5500]]))
        >>> table.close()
    """

    def __init__(self, path: str | Path, n_total: int, offset: int = 0, *, reseed_torch: bool = False,
                 goal_key: NestedKey = "desired_goal", start_key: NestedKey = "object_start",
                 achieved_goal_key: NestedKey = "achieved_goal") -> None:
        super().__init__(in_keys=[], out_keys=[goal_key])
        self.path, self.n_total, self.offset = str(path), int(n_total), int(offset)
        self.reseed_torch = bool(reseed_torch)
        self.start_key, self.achieved_goal_key = start_key, achieved_goal_key
        self._seed = -1.0
        self._env_checked = False

    def set_container(self, container) -> None:
        self._env_checked = False
        super().set_container(container)

    def _rows(self, tensordict: TensorDictBase | None, batch_size: torch.Size) -> np.ndarray:
        n = math.prod(batch_size)
        if self.offset + n > self.n_total:
            raise ValueError(f"rows {self.offset}..{self.offset + n - 1} are outside the {self.n_total} assignments")
        mask = reset_mask(tensordict, batch_size)
        return np.arange(n) if mask is None else mask.reshape(-1).cpu().numpy().nonzero()[0]

    def _assigned(self, rows: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The reset rows with an active assignment, and their table rows."""
        if len(rows) == 0:
            return rows, np.zeros((0, AssignmentTable.COLUMNS))
        table = AssignmentTable.read(self.path, self.n_total, self.offset + rows)
        active = table[:, 0] > 0
        return rows[active], table[active]

    def _reseed(self) -> None:
        seed = float(AssignmentTable.read(self.path, self.n_total, np.arange(self.offset, self.offset + 1))[0, 6])
        if seed < 0 or seed == self._seed:
            return
        self._seed = seed
        seq = np.random.SeedSequence([int(seed), self.offset])     # one stream per (batch, worker)
        env_seed, torch_seed = seq.generate_state(2, np.uint32)
        self.parent.base_env.set_seed(int(env_seed), static_seed=True)
        if self.reseed_torch:
            if multiprocessing.parent_process() is None:
                raise RuntimeError("AssignedStartGoal(reseed_torch=True) reseeds torch's global generator: it runs "
                                   "only in a collector worker process, not in the main process")
            torch.manual_seed(int(torch_seed))

    def _reset_env_preprocess(self, tensordict: TensorDictBase | None) -> TensorDictBase | None:
        base = self.parent.base_env
        mask = reset_mask(tensordict, base.batch_size)
        if mask is None or bool(mask.all()):
            self._reseed()                                      # partial resets keep the batch's stream
        rows, table = self._assigned(self._rows(tensordict, base.batch_size))
        if len(rows) == 0 or np.isnan(table[:, 1:3]).all():
            return tensordict
        start = torch.full((math.prod(base.batch_size), 2), float("nan"), dtype=torch.float64)
        start[torch.as_tensor(rows)] = torch.as_tensor(table[:, 1:3])
        start = start.reshape(*base.batch_size, 2)
        if tensordict is None:
            from tensordict import TensorDict

            tensordict = TensorDict({}, batch_size=base.batch_size, device=base.device)
        return tensordict.set(self.start_key, start)

    def _reset(self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase) -> TensorDictBase:
        if not self._env_checked:
            check_takes_goals(self, self.out_keys[0])
            self._env_checked = True
        batch = tensordict_reset.batch_size
        rows, table = self._assigned(self._rows(tensordict, batch))
        if len(rows) == 0:
            return tensordict_reset
        idx = torch.as_tensor(rows)
        placed = ~np.isnan(table[:, 1:3]).any(-1)
        if placed.any():
            ag = tensordict_reset.get(self.achieved_goal_key)
            ag = ag.reshape(-1, ag.shape[-1])[idx[torch.as_tensor(placed)], :2]
            want = torch.as_tensor(table[placed, 1:3], dtype=ag.dtype)
            if not torch.allclose(ag, want, atol=1e-4):
                raise GoalProtocolError(
                    f"{type(self.parent.base_env).__name__} did not put the object at the assigned start: it does "
                    f"not read {self.start_key!r} from the reset input (docs/transforms.md)")
        goal = tensordict_reset.get(self.out_keys[0])
        flat = goal.reshape(-1, goal.shape[-1]).clone()
        flat[idx] = torch.as_tensor(table[:, 3:6], dtype=flat.dtype)
        tensordict_reset.set(self.out_keys[0], flat.reshape(goal.shape))
        return tensordict_reset

    def _call(self, next_tensordict: TensorDictBase) -> TensorDictBase:
        return next_tensordict

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        """A tensordict passes through: the assignments act at an env's reset only."""
        return tensordict

    def transform_observation_spec(self, observation_spec: TensorSpec) -> TensorSpec:
        return _goal_spec(self, observation_spec, self.out_keys[0])

    def __repr__(self) -> str:
        return f"{type(self).__name__}(n_total={self.n_total}, offset={self.offset}, out_keys={self.out_keys})"
