"""Where and how the puck touches an obstacle in test episodes: the N = 0 shortfall, taken apart.

The Fig. 9 protocol (paper Sec. VI-B) fails an episode at N = 0 for a single step with a puck-obstacle MuJoCo ``contact``.
:func:`contact_geometry` describes those steps from the simulator's boxes (which a Bbox-HGG env overwrites with the
encoder's: :func:`keep_simulator_boxes` copies them first): which side of the obstacle the puck touches (its long
**face** or its **end** along the direction it moves), whether the puck is still on its start side of the obstacle
(**before** passing it) or beyond it, whether the puck was still, whether the obstacle's end was moving into it, and
whether the gripper was at the puck (pushing it into the obstacle).
"""
from __future__ import annotations

import torch
from tensordict import TensorDictBase
from torchrl.envs import EnvBase, RenameTransform

from bbhgg.envs.tasks import TaskSpec

__all__ = ["SIM_OBSTACLE_BOXES", "keep_simulator_boxes", "contact_geometry"]

SIM_OBSTACLE_BOXES = "sim_obstacle_boxes"   # where keep_simulator_boxes copies the env's own obstacle boxes


def keep_simulator_boxes(env: EnvBase, key: str = SIM_OBSTACLE_BOXES) -> EnvBase:
    """Copies the base env's ``obstacle_boxes`` to ``key`` before any transform replaces them (in place).

    A TorchRL :class:`~torchrl.envs.RenameTransform` with ``create_copy=True``, inserted first in the env's
    transforms, so the encoder's boxes still go to the agent and the simulator's come out beside them.

    Examples:
        >>> from torchrl.envs import TransformedEnv
        >>> from bbhgg.envs import FetchObstacleEnv
        >>> env = keep_simulator_boxes(TransformedEnv(FetchObstacleEnv("FetchMovingObstacle", n_envs=2, seed=0)))
        >>> env.rollout(2)["next", "sim_obstacle_boxes"].shape
        torch.Size([2, 2, 1, 4])
    """
    env.insert_transform(0, RenameTransform(["obstacle_boxes"], [key], create_copy=True))
    return env


def contact_geometry(td: TensorDictBase, task: TaskSpec, *, boxes_key: str = SIM_OBSTACLE_BOXES,
                     still: float = 1e-3, gripper_gap: float = 0.02) -> dict[str, dict[str, float | None]]:
    """The contact steps of a test rollout ``[n_envs, T]``, for the touched successes and the touched failures.

    For every step with a puck-obstacle ``contact`` the touched obstacle is the one whose box is nearest the puck's
    centre; its **axis** is the one it moves along (the longer side for a static one). The step counts as

    * ``end``: the puck's centre lies beyond the obstacle's extent along that axis (it touches the end; else the
      long ``face``);
    * ``before``: the puck's centre is on the side of the obstacle it started on (not yet past it);
    * ``still``: the puck moved less than ``still`` metres over the step;
    * ``swept``: an ``end`` step with the obstacle moving toward the puck (its end ran into it);
    * ``pushed``: the grip site within ``gripper_gap`` of the puck's rim (xy) as the step starts: the gripper at
      the puck.

    Positions (``end``, ``before``) are the puck's after the step, when MuJoCo reports the contact.

    Args:
        td: a rollout with ``achieved_goal`` (root, ``[n_envs, T, 3]``), ``observation`` (the grip site first),
            ``boxes_key`` at the root and under ``"next"`` (``[n_envs, T, K, 4]``, the simulator's boxes),
            and ``("next", "contact")``, ``("next", "is_success")``, ``("next", "achieved_goal")``.
        task: its task (obstacle axes and the puck's radius).

    Keyword Args:
        boxes_key: the simulator's obstacle boxes. Defaults to :data:`SIM_OBSTACLE_BOXES`.
        still (float): metres per step below which the puck counts as still. Defaults to 1e-3.
        gripper_gap (float): metres between grip site and puck rim for ``pushed``. Defaults to 0.02.

    Returns:
        ``{"touched_success": {...}, "touched_failure": {...}}``, each with ``episodes`` (share of all episodes),
        ``contact_steps`` (mean per touched episode), ``first_step`` (median step of the first contact, 0-based),
        and the shares of the contact steps that are ``end``, ``before``, ``still``, ``swept``, ``pushed``
        (None where there is no such episode).

    Examples:
        >>> from tensordict import TensorDict
        >>> from bbhgg.envs import get_task
        >>> task = get_task("FetchSlideObstacle")         # the bar moves along y; the puck starts at x 1.11
        >>> ag = torch.tensor([[1.11, 0.75, 0.42], [1.17, 0.75, 0.42]])[None]     # one episode, two steps
        >>> boxes = torch.tensor([[1.26, 0.75, 0.04, 0.17]]).expand(1, 2, 1, 4)
        >>> td = TensorDict({"achieved_goal": ag, "observation": torch.zeros(1, 2, 25), "sim_obstacle_boxes": boxes,
        ...     "next": {"achieved_goal": ag.roll(-1, 1), "sim_obstacle_boxes": boxes,
        ...              "contact": torch.tensor([[[False], [True]]]), "is_success": torch.tensor([[[False], [True]]])}},
        ...     [1, 2])
        >>> out = contact_geometry(td, task)["touched_success"]
        >>> out["episodes"], out["first_step"], out["end"], out["before"]   # its face, on the start side
        (1.0, 1.0, 0.0, 1.0)
    """
    nxt = td["next"]
    contact = nxt["contact"][..., 0].bool()                               # [E, T]
    success = nxt["is_success"][:, -1, 0].bool()                          # [E]
    puck = nxt["achieved_goal"][..., :2]                                  # [E, T, 2]: after the step
    boxes = nxt[boxes_key]                                                # [E, T, K, 4]
    centre, half = boxes[..., :2], boxes[..., 2:]
    gap = ((puck[..., None, :] - centre).abs() - half).amax(-1)           # [E, T, K]: box-norm gap of the centre
    k = gap.argmin(-1)                                                    # the touched obstacle
    pick = lambda x: x.gather(-2, k[..., None, None].expand(*k.shape, 1, x.shape[-1]))[..., 0, :]  # noqa: E731
    c, h = pick(centre), pick(half)                                       # [E, T, 2]
    axes = torch.tensor([o.axis if o.axis is not None else int(o.half[1] > o.half[0]) for o in task.obstacles])
    axis = axes[k]                                                        # [E, T]
    take = lambda x, a: x.gather(-1, a[..., None])[..., 0]                # noqa: E731
    along, across = take(puck - c, axis), take(puck - c, 1 - axis)
    start_across = take(td["achieved_goal"][:, :1, :2].expand_as(puck) - c, 1 - axis)
    end = along.abs() > take(h, axis)
    before = torch.sign(across) == torch.sign(start_across)
    moved = (nxt["achieved_goal"][..., :2] - td["achieved_goal"][..., :2]).norm(dim=-1)
    bar_v = take(c - pick(td[boxes_key][..., :2]), axis)                 # the obstacle's move over the step
    swept = end & (bar_v * along > 0)
    grip = td["observation"][..., :2]
    pushed = (grip - td["achieved_goal"][..., :2]).norm(dim=-1) < task.puck.size[0] + gripper_gap
    steps = contact.sum(-1)
    first = torch.where(contact, torch.arange(contact.shape[1]), contact.shape[1]).amin(-1)
    out = {}
    for name, group in (("touched_success", success & (steps > 0)), ("touched_failure", ~success & (steps > 0))):
        mask = contact & group[:, None]
        n = int(mask.sum())
        share = lambda x: (x & mask).sum().item() / n if n else None  # noqa: E731
        out[name] = {"episodes": group.float().mean().item(),
                     "contact_steps": steps[group].float().mean().item() if group.any() else None,
                     "first_step": first[group].float().median().item() if group.any() else None,
                     "end": share(end), "before": share(before), "still": share(moved < still),
                     "swept": share(swept), "pushed": share(pushed)}
    return out
