"""Hands HGG's exploration goals to the envs at reset."""
from __future__ import annotations

import os
import tempfile
from pathlib import Path

import numpy as np
import torch
from tensordict import TensorDictBase
from torchrl.envs import Transform

from bbhgg.hgg.sampler import HGGSampler

__all__ = ["HGGGoalTransform", "AssignedStartGoal", "AssignmentTable"]


class HGGGoalTransform(Transform):
    """At every reset, replace the reset envs' ``desired_goal`` with HGG's exploration goals.

    The reset envs' ``(achieved_goal, desired_goal)`` are the target pairs of one matching
    (:meth:`HGGSampler.sample`); the chosen goals are written into the reset tensordict and into the base env
    (``set_desired_goal``), so the env's reward and success use them too. This composes with a collector: each
    collector batch of whole episodes starts with one reset, hence one matching per cycle. While
    ``enabled`` is False (e.g. for HER, or after HGG stopped) the env's own goals pass through.

    ``last_targets`` and ``last_goals`` keep the latest reset's targets and goals (None when nothing was
    matched), for the stop rule
    (:meth:`HGGSampler.update_stop`) and for logging.

    Args:
        sampler (HGGSampler): the matching sampler.

    Keyword Args:
        enabled (bool): Defaults to True.

    Examples:
        >>> from bbhgg.envs import make_env
        >>> from bbhgg.hgg import HGGSampler, TrajectoryPool
        >>> from torchrl.envs import TransformedEnv
        >>> sampler = HGGSampler(TrajectoryPool(10), lambda td: torch.zeros(td.shape[0]))
        >>> env = TransformedEnv(make_env("FetchPush", 2, seed=0), HGGGoalTransform(sampler))
        >>> td = env.reset()  # empty pool: the env's goals plus noise
        >>> torch.allclose(td["desired_goal"], torch.as_tensor(env.base_env._goal, dtype=torch.float32))
        True
    """

    def __init__(self, sampler: HGGSampler, *, enabled: bool = True) -> None:
        super().__init__(in_keys=[], out_keys=[])
        self.sampler = sampler
        self.enabled = bool(enabled)
        self.last_targets: torch.Tensor | None = None
        self.last_goals: torch.Tensor | None = None

    def _reset(self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase) -> TensorDictBase:
        if not (self.enabled and self.sampler.active):
            self.last_targets = self.last_goals = None  # nothing matched at this reset
            return tensordict_reset
        n = tensordict_reset.shape[0]
        mask = None if tensordict is None else tensordict.get("_reset", None)
        rows = torch.arange(n) if mask is None else mask.reshape(n).nonzero().squeeze(-1)
        if rows.numel() == 0:
            return tensordict_reset
        targets = tensordict_reset["desired_goal"][rows]
        goals = self.sampler.sample(tensordict_reset["achieved_goal"][rows], targets).to(targets.dtype)
        self.parent.base_env.set_desired_goal(goals, rows.numpy())
        goal = tensordict_reset["desired_goal"].clone()
        goal[rows] = goals
        tensordict_reset.set("desired_goal", goal)
        self.last_targets, self.last_goals = targets, goals
        return tensordict_reset

    def _call(self, next_tensordict: TensorDictBase) -> TensorDictBase:
        return next_tensordict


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
        path (str or Path, optional): the file; a fresh temporary file by default (removed by :meth:`close`).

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
        del self._table
        if self._owned and os.path.exists(self.path):
            os.remove(self.path)


class AssignedStartGoal(Transform):
    """At every reset, put each reset env's puck at an assigned start and give it an assigned goal.

    The assignments come from an :class:`AssignmentTable` (its file ``path``) that a learner in another process
    fills before each collection batch: this is how HGG's goals reach envs that TorchRL's multi-process
    collectors run in worker processes. The learner draws the target pairs itself
    (:meth:`bbhgg.envs.FetchObstacleEnv.sample_start_goal`), matches them, and writes starts and exploration
    goals; this env's simulation ``i`` reads row ``offset + i``. Rows not marked active keep the env's own
    draws. Put it first in a ``Compose``: the transforms after it (perception, state extension) see the placed
    puck. When the table carries a batch seed, the first full reset that sees a new seed reseeds, before the base
    env resets, the env's generator and this process's torch generator (the exploration noise of a collector
    worker), both from ``SeedSequence([seed, offset])``: each batch is then a function of the
    learner's seeds only, which is what makes a resumed multi-process run repeat an uninterrupted one.

    Args:
        path (str or Path): the :class:`AssignmentTable` file.
        n_total (int): the table's rows.
        offset (int): the row of this env's first simulation.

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

    def __init__(self, path: str | Path, n_total: int, offset: int = 0) -> None:
        super().__init__(in_keys=[], out_keys=[])
        self.path, self.n_total, self.offset = str(path), int(n_total), int(offset)
        self._seed = -1.0

    def _reset_env_preprocess(self, tensordict: TensorDictBase | None) -> TensorDictBase | None:
        mask = None if tensordict is None else tensordict.get("_reset", None)
        if mask is not None and not bool(mask.all()):
            return tensordict                                   # partial resets keep the batch's stream
        base = self.parent.base_env
        seed = float(AssignmentTable.read(self.path, self.n_total, np.arange(self.offset, self.offset + 1))[0, 6])
        if seed >= 0 and seed != self._seed:
            self._seed = seed
            seq = np.random.SeedSequence([int(seed), self.offset])     # one stream per (batch, worker)
            base._rng = np.random.default_rng(seq)
            torch.manual_seed(int(seq.generate_state(1, np.uint64)[0]))
        return tensordict

    def _reset(self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase) -> TensorDictBase:
        n = tensordict_reset.shape[0]
        if self.offset + n > self.n_total:
            raise ValueError(f"rows {self.offset}..{self.offset + n - 1} are outside the {self.n_total} assignments")
        mask = None if tensordict is None else tensordict.get("_reset", None)
        rows = np.arange(n) if mask is None else mask.reshape(n).cpu().numpy().nonzero()[0]
        if len(rows):
            table = AssignmentTable.read(self.path, self.n_total, self.offset + rows)
            rows = rows[table[:, 0] > 0]
            table = table[table[:, 0] > 0]
        if len(rows) == 0:
            return tensordict_reset
        base = self.parent.base_env
        base.set_desired_goal(table[:, 3:6], rows)
        placed = base.place(object_xy=table[:, 1:3], rows=rows)
        if len(rows) == n:
            return tensordict_reset.update(placed)
        idx = torch.as_tensor(rows)
        for key in placed.keys(True, True):
            value = tensordict_reset.get(key).clone()
            value[idx] = placed.get(key)[idx]
            tensordict_reset.set(key, value)
        return tensordict_reset

    def _call(self, next_tensordict: TensorDictBase) -> TensorDictBase:
        return next_tensordict
