"""Batched TorchRL envs of the Fetch push tasks with moving obstacles (paper Sec. VI-A, Tables III-IV; docs/design.md).

Examples:
    >>> from bbhgg.envs import make_env, task_names
    >>> task_names()
    ['FetchMovingObstacle', 'FetchMovingCom', 'FetchDoubleObstacle', 'FetchSlideObstacle', 'FetchPush']
    >>> env = make_env("FetchPush", n_envs=2, seed=0)
    >>> env.reset()["observation"].shape
    torch.Size([2, 25])
"""
from __future__ import annotations

import bbhgg  # noqa: F401  (sets MUJOCO_GL=egl unless set)
from bbhgg.envs.camera import TopDownCamera  # noqa: E402
from bbhgg.envs.fetch import OBSERVATION_LAYOUT, FetchObstacleEnv  # noqa: E402
from bbhgg.envs.tasks import TASKS, ObstacleSpec, PuckSpec, TaskSpec, get_task, task_names  # noqa: E402

__all__ = ["FetchObstacleEnv", "OBSERVATION_LAYOUT", "TopDownCamera", "TASKS", "TaskSpec", "PuckSpec",
           "ObstacleSpec", "get_task", "task_names", "make_env"]


def make_env(task: str | TaskSpec, n_envs: int = 1, **kwargs) -> FetchObstacleEnv:
    """Build a task's batched env by name.

    Args:
        task: a name from :func:`task_names` or a :class:`TaskSpec`.
        n_envs: number of simulations.
        **kwargs: passed to :class:`FetchObstacleEnv` (``from_pixels``, ``pixel_size``, ``seed``, ...).

    Raises:
        KeyError: for an unknown task name; the message lists the known ones.
    """
    return FetchObstacleEnv(get_task(task), n_envs, **kwargs)
