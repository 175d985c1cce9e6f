"""Deterministic test episodes: success at the last step, and contact steps for the tolerance protocol."""
from __future__ import annotations

import torch
from tensordict import TensorDictBase
from torchrl.envs import EnvBase
from torchrl.envs.utils import ExplorationType, set_exploration_type

__all__ = ["evaluate", "deterministic_rollout", "episode_metrics"]


@torch.no_grad()
def deterministic_rollout(env: EnvBase, policy) -> TensorDictBase:
    """One deterministic episode in each of the env's ``n_envs`` simulations: the rollout, ``[n_envs, T]``."""
    horizon = env.base_env.horizon if hasattr(env, "base_env") else env.horizon
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        return env.rollout(horizon, policy, auto_reset=True, break_when_any_done=False)


def episode_metrics(td: TensorDictBase, tolerances: tuple[int, ...] = (0, 2, 4)) -> dict[str, float]:
    """The test figures of a rollout ``[n_envs, T]`` (see :func:`evaluate`)."""
    nxt = td["next"]
    success = nxt["is_success"][:, -1, 0]
    contacts = nxt["contact"][..., 0].sum(-1)
    out = {
        "success": success.float().mean().item(),
        "contact_steps": contacts.float().mean().item(),
        "collision_steps": nxt["collision"][..., 0].sum(-1).float().mean().item(),
        "final_distance": (nxt["achieved_goal"][:, -1] - nxt["desired_goal"][:, -1]).norm(dim=-1).mean().item(),
    }
    for k in tolerances:
        out[f"success_N{k}"] = (success & (contacts <= k)).float().mean().item()
    return out


def evaluate(env: EnvBase, policy, *, tolerances: tuple[int, ...] = (0, 2, 4)) -> dict[str, float]:
    """Run one episode in each of the env's ``n_envs`` simulations with the deterministic policy.

    Returns:
        ``success`` (``is_success`` at the last step, no collision criterion), ``success_N<k>`` (success and at
        most ``k`` steps with a puck-obstacle MuJoCo ``contact``, the paper's Fig. 9 protocol),
        ``contact_steps`` and ``collision_steps`` (means per episode) and ``final_distance``.
    """
    return episode_metrics(deterministic_rollout(env, policy), tolerances)
