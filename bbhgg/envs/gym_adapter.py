"""A gymnasium goal-env view of one :class:`~bbhgg.envs.FetchObstacleEnv` simulation, for gymnasium-based peers.

Needs the optional ``peer`` extra (``pip install -e ".[peer]"``); nothing else in ``bbhgg`` imports this module.
"""
from __future__ import annotations

from typing import Any

import numpy as np
import torch
from tensordict import TensorDict

try:
    import gymnasium
    from gymnasium import spaces
except ImportError as e:  # pragma: no cover - exercised only without the extra
    raise ImportError("bbhgg.envs.gym_adapter needs gymnasium: pip install -e '.[peer]'") from e

from bbhgg.envs.fetch import OBS_DIM, FetchObstacleEnv
from bbhgg.envs.tasks import TaskSpec

__all__ = ["GoalEnvAdapter"]

_GOAL_KEYS = ("observation", "achieved_goal", "desired_goal")


class GoalEnvAdapter(gymnasium.Env):
    """One simulation of a Fetch task as a gymnasium goal env (the interface SB3's ``HerReplayBuffer`` expects).

    Observations are a ``spaces.Dict`` of float32 ``observation`` [25], ``achieved_goal`` [3] and
    ``desired_goal`` [3]; actions are ``Box(-1, 1, (4,))``. ``step`` returns ``terminated=False`` and
    ``truncated=True`` at the task's horizon T; ``info["is_success"]`` is the env's success flag. The reward
    is the env's own (-1, or 0 within ``distance_threshold``), and :meth:`compute_reward` recomputes it for any
    batch of goals.

    ``reset(seed=s)`` reseeds the wrapped env's generator with ``s`` (so it replays the episodes of
    ``make_env(task, 1, seed=s)``); ``reset()`` continues the current stream.

    Args:
        env: a :class:`FetchObstacleEnv` with ``n_envs=1``, or a task name / :class:`TaskSpec` to build one.
        seed: seed of a built env (ignored when ``env`` is an env).
        **env_kwargs: passed to :class:`FetchObstacleEnv` when building one.

    Raises:
        ValueError: for an env with ``n_envs != 1``.

    Examples:
        >>> env = GoalEnvAdapter("FetchPush", seed=0)
        >>> obs, info = env.reset(seed=0)
        >>> obs["observation"].shape, obs["desired_goal"].dtype
        ((25,), dtype('float32'))
        >>> obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
        >>> float(env.compute_reward(obs["achieved_goal"], obs["desired_goal"], info)) == reward
        True
    """

    metadata = {"render_modes": []}

    def __init__(self, env: FetchObstacleEnv | str | TaskSpec = "FetchPush", *, seed: int | None = None,
                 **env_kwargs) -> None:
        if not isinstance(env, FetchObstacleEnv):
            env = FetchObstacleEnv(env, 1, seed=seed, **env_kwargs)
        if env.n_envs != 1:
            raise ValueError(f"GoalEnvAdapter wraps one simulation, got an env with n_envs={env.n_envs}")
        self.env = env
        self.task = env.task
        self.distance_threshold = float(env.task.distance_threshold)
        self.horizon = int(env.horizon)
        box = lambda n: spaces.Box(-np.inf, np.inf, (n,), dtype=np.float32)  # noqa: E731
        self.observation_space = spaces.Dict(
            {"observation": box(OBS_DIM), "achieved_goal": box(3), "desired_goal": box(3)})
        self.action_space = spaces.Box(-1.0, 1.0, (4,), dtype=np.float32)

    @staticmethod
    def _obs(td: TensorDict) -> dict[str, np.ndarray]:
        return {k: td[k][0].numpy().copy() for k in _GOAL_KEYS}

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        if seed is not None:
            self.env.set_seed(int(seed), static_seed=True)
        td = self.env.reset()
        return self._obs(td), {"is_success": bool(td["is_success"][0, 0])}

    def step(self, action):
        a = torch.as_tensor(np.asarray(action, dtype=np.float32).reshape(1, 4))
        td = self.env.step(TensorDict({"action": a}, batch_size=[1]))["next"]
        info = {"is_success": bool(td["is_success"][0, 0])}
        return self._obs(td), float(td["reward"][0, 0]), False, bool(td["truncated"][0, 0]), info

    def compute_reward(self, achieved_goal, desired_goal, info=None) -> np.ndarray:
        """The sparse reward ``-(||achieved_goal - desired_goal|| >= distance_threshold)``, float32, over a batch.

        Args:
            achieved_goal, desired_goal: ``[..., 3]`` arrays (broadcast against each other).
            info: unused (the reward depends on the goals only); accepted for the goal-env signature.

        Returns:
            ``[...]`` float32 rewards: 0 within the threshold, -1 outside (the env's reward and success rule).
        """
        d = np.linalg.norm(np.asarray(achieved_goal, np.float64) - np.asarray(desired_goal, np.float64), axis=-1)
        return -(d >= self.distance_threshold).astype(np.float32)

    def close(self) -> None:
        self.env.close(raise_if_closed=False)
