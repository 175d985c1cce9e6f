"""Deterministic test episodes: success at the last step, and contact steps for the tolerance protocol."""
from __future__ import annotations

import torch
from tensordict import TensorDictBase
from torchrl.envs import EnvBase
from torchrl.envs.utils import ExplorationType, set_exploration_type

__all__ = ["evaluate", "deterministic_rollout", "episode_metrics", "episode_outcomes", "OUTCOMES"]

OUTCOMES = ("clean", "touched", "untouched", "wrong_goal", "short", "overshot", "missed")   # episode_outcomes' parts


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


def episode_outcomes(td: TensorDictBase, goal_centres, *, moved_min: float = 0.01) -> dict[str, float | None]:
    """Where the test episodes of a rollout ``[n_envs, T]`` end: the failures split by what went wrong.

    Each episode falls in exactly one outcome (shares of all episodes, summing to 1):

    * ``clean``: ``is_success`` at the last step and no puck-obstacle ``contact`` step (success at N = 0);
    * ``touched``: success with at least one contact step (counted at N = 2 or 4, not at N = 0);
    * ``untouched``: failed and the puck moved less than ``moved_min`` (metres) over the episode;
    * ``wrong_goal``: failed and the puck ended nearer another goal centre than its own goal's (tasks with several
      goal regions, FetchSlideObstacle's two corners);
    * ``short``: failed and the puck ended farther from the goal than half its start distance;
    * ``overshot``: failed and the puck ended past the goal along the start-goal line;
    * ``missed``: the other failures (more than halfway, not past the goal: stopped short of it or beside it).

    ``failed_distance`` is the median final puck-goal distance of the failures in which the puck moved (None if
    none).

    Per goal region ``i`` (the episode's nearest centre of ``goal_centres``) also ``episodes_goal<i>`` (its share
    of the episodes) and ``success_goal<i>`` (success without the collision criterion among them; None if none).

    Args:
        td: a rollout with ``achieved_goal``, ``desired_goal`` (at the root, first step = the start) and
            ``("next", "is_success")``, ``("next", "contact")``, ``("next", "achieved_goal")``.
        goal_centres: the task's goal centres, ``[G, 2]`` or more columns (x, y used).

    Keyword Args:
        moved_min (float): below this the puck counts as untouched. Defaults to 0.01.

    Examples:
        >>> from tensordict import TensorDict
        >>> ag0 = torch.tensor([[0.0, 0.0], [0.0, 0.0]]); g = torch.tensor([[1.0, 0.0], [1.0, 0.0]])
        >>> end = torch.tensor([[1.0, 0.0], [0.2, 0.0]])              # one at the goal, one 20 % of the way
        >>> td = TensorDict({"achieved_goal": ag0[:, None], "desired_goal": g[:, None],
        ...                  "next": {"achieved_goal": end[:, None], "contact": torch.zeros(2, 1, 1, dtype=torch.bool),
        ...                           "is_success": torch.tensor([[[True]], [[False]]])}}, [2, 1])
        >>> out = episode_outcomes(td, [(1.0, 0.0)]); out["clean"], out["short"]
        (0.5, 0.5)
    """
    nxt = td["next"]
    success = nxt["is_success"][:, -1, 0].bool()
    touched = nxt["contact"][..., 0].any(-1)
    start, goal = td["achieved_goal"][:, 0, :2], td["desired_goal"][:, 0, :2]
    end = nxt["achieved_goal"][:, -1, :2]
    centres = torch.as_tensor(goal_centres, dtype=end.dtype, device=end.device)[:, :2]
    region = torch.cdist(goal, centres).argmin(-1)
    nearest_end = torch.cdist(end, centres).argmin(-1)
    moved = (end - start).norm(dim=-1) >= moved_min
    failed = ~success
    wrong = failed & moved & (nearest_end != region) if len(centres) > 1 else torch.zeros_like(failed)
    line = goal - start
    short = failed & moved & ~wrong & ((end - goal).norm(dim=-1) > 0.5 * line.norm(dim=-1))
    past = ((end - start) * line).sum(-1) > (line * line).sum(-1)      # projected beyond the goal
    overshot = failed & moved & ~wrong & ~short & past
    parts = (success & ~touched, success & touched, failed & ~moved, wrong, short, overshot,    # OUTCOMES' order
             failed & moved & ~wrong & ~short & ~overshot)
    out: dict[str, float | None] = {k: v.float().mean().item() for k, v in zip(OUTCOMES, parts)}
    gone = failed & moved
    out["failed_distance"] = (end - goal).norm(dim=-1)[gone].median().item() if gone.any() else None
    for i in range(len(centres)):
        mine = region == i
        out[f"episodes_goal{i}"] = mine.float().mean().item()
        out[f"success_goal{i}"] = success[mine].float().mean().item() if mine.any() else None
    return out


def evaluate(env: EnvBase, policy, *, tolerances: tuple[int, ...] = (0, 2, 4),
             goal_centres=None) -> dict[str, float | None]:
    """Run one episode in each of the env's ``n_envs`` simulations with the deterministic policy.

    Args:
        env: the test env, ``batch_size=[n_envs]``.
        policy: the acting policy (run under ``ExplorationType.DETERMINISTIC``).

    Keyword Args:
        tolerances: the N of ``success_N<k>``. Defaults to ``(0, 2, 4)``.
        goal_centres: the task's goal centres (``TaskSpec.goal_centres``); when given, the result also holds
            :func:`episode_outcomes` under ``outcome_<name>`` keys (``outcome_untouched``: the share of
            parked episodes, ...). Defaults to ``None`` (no outcomes).

    Returns:
        ``success`` (``is_success`` at the last step, no collision criterion), ``success_N<k>`` (success and at
        most ``k`` steps with a puck-obstacle MuJoCo ``contact``, the paper's Fig. 9 protocol),
        ``contact_steps`` and ``collision_steps`` (means per episode) and ``final_distance``; with
        ``goal_centres``, the ``outcome_*`` figures (an empty one is None).

    Examples:
        >>> from bbhgg.envs import FetchObstacleEnv, get_task
        >>> env = FetchObstacleEnv("FetchSlideObstacle", n_envs=2, seed=0)
        >>> out = evaluate(env, lambda td: td.set("action", torch.zeros(*td.batch_size, 4)),
        ...                goal_centres=get_task("FetchSlideObstacle").goal_centres)
        >>> out["success"], out["outcome_untouched"]                       # a still arm leaves the puck alone
        (0.0, 1.0)
    """
    td = deterministic_rollout(env, policy)
    out: dict[str, float | None] = dict(episode_metrics(td, tolerances))
    if goal_centres is not None:
        out.update({f"outcome_{k}": v for k, v in episode_outcomes(td, goal_centres).items()})
    return out
