"""contact_geometry: which side of an obstacle the puck touches, when, and how (synthetic rollouts and a real env);
keep_simulator_boxes: the simulator's boxes survive a transform that replaces ``obstacle_boxes``."""
from __future__ import annotations

import numpy as np
import pytest
import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import TensorDictModule
from torchrl.envs import Transform, TransformedEnv

from bbhgg.envs import get_task, make_env
from bbhgg.train.contacts import SIM_OBSTACLE_BOXES, contact_geometry, keep_simulator_boxes

TASK = get_task("FetchMovingObstacle")   # the bar moves along x at y 0.75, half (0.09, 0.03); the puck starts at y 0.93
BAR_Y, HX = 0.75, 0.09


def rollout(puck, bar_x, contact, success, grip=None):
    """``[n, T]`` rollout: ``puck`` ``[n, T + 1, 2]`` (start first), ``bar_x`` ``[n, T + 1]``, ``contact`` ``[n, T]``."""
    puck, bar_x = torch.tensor(puck, dtype=torch.float32), torch.tensor(bar_x, dtype=torch.float32)
    n, T = puck.shape[0], puck.shape[1] - 1
    ag = torch.cat([puck, torch.full((n, T + 1, 1), 0.425)], -1)
    boxes = torch.stack([bar_x, torch.full_like(bar_x, BAR_Y), torch.full_like(bar_x, HX),
                         torch.full_like(bar_x, 0.03)], -1)[:, :, None]
    obs = torch.zeros(n, T, 25)
    obs[..., :2] = torch.tensor(grip, dtype=torch.float32) if grip is not None else puck[:, :-1] + 0.5   # far away
    done = torch.zeros(n, T, 1, dtype=torch.bool)
    done[:, -1, 0] = torch.tensor(success)
    return TensorDict({"achieved_goal": ag[:, :-1], "observation": obs, SIM_OBSTACLE_BOXES: boxes[:, :-1],
                       "next": {"achieved_goal": ag[:, 1:], SIM_OBSTACLE_BOXES: boxes[:, 1:],
                                "contact": torch.tensor(contact)[..., None], "is_success": done}}, [n, T])


def test_end_face_before_swept_still_pushed():
    td = rollout(
        puck=[[(1.40, 0.93), (1.40, 0.76), (1.40, 0.74), (1.40, 0.57)],    # crosses; the bar's end runs into it
              [(1.30, 0.93), (1.30, 0.82), (1.30, 0.80), (1.30, 0.80)],    # stops on the bar's face, before it
              [(1.10, 0.93), (1.10, 0.80), (1.10, 0.70), (1.10, 0.57)]],   # crosses untouched
        bar_x=[[1.26, 1.28, 1.30, 1.32], [1.30, 1.30, 1.30, 1.30], [1.40, 1.40, 1.40, 1.40]],
        contact=[[False, True, False], [False, True, True], [False, False, False]],
        success=[True, False, True],
        grip=[[(1.0, 1.0)] * 3, [(1.0, 1.0), (1.30, 0.86), (1.30, 0.86)], [(1.0, 1.0)] * 3])
    out = contact_geometry(td, TASK)
    win, lose = out["touched_success"], out["touched_failure"]
    assert win["episodes"] == pytest.approx(1 / 3) and lose["episodes"] == pytest.approx(1 / 3)
    assert win["contact_steps"] == 1 and lose["contact_steps"] == 2
    assert win["first_step"] == 1 and lose["first_step"] == 1
    # the crossing puck: 0.10 from the bar's centre along x (beyond its 0.09), past the centre line, the bar coming
    assert (win["end"], win["before"], win["swept"], win["still"], win["pushed"]) == (1.0, 0.0, 1.0, 0.0, 0.0)
    # the stopped puck: on the face, on its start side; moving at the first contact step, still at the second;
    # the grip site 4 and 6 cm from its centre (within the 4.5 cm rim + 2 cm)
    assert (lose["end"], lose["before"], lose["swept"], lose["still"], lose["pushed"]) == (0.0, 1.0, 0.0, 0.5, 1.0)


def test_no_touched_episode_gives_none():
    td = rollout(puck=[[(1.10, 0.93), (1.10, 0.57)]], bar_x=[[1.40, 1.40]], contact=[[False]], success=[True])
    out = contact_geometry(td, TASK)
    assert out["touched_success"]["episodes"] == 0.0
    assert all(v is None for k, v in out["touched_success"].items() if k != "episodes")


def test_the_touched_obstacle_of_several_and_a_static_wall_long_side():
    """FetchMovingCom: the puck against the static yellow wall (long along y): its face, not an end."""
    task = get_task("FetchMovingCom")
    env = make_env(task, 1, seed=0)
    td0 = env.reset()
    wall = td0["obstacle_boxes"][0, 2].double().numpy()                # yellow: half (0.02, 0.15)
    r = env.object_half[0]
    td = env.place(object_xy=np.array([[wall[0] - wall[2] - r + 0.002, wall[1]]]))   # into its -x face
    env.close()
    roll = torch.stack([td, td], 1)                                   # two still steps in contact
    roll.set("next", roll.select("achieved_goal", "obstacle_boxes", "contact", "is_success").clone())
    roll["next", "is_success"][:] = False
    out = contact_geometry(roll, task, boxes_key="obstacle_boxes")["touched_failure"]
    assert bool(td["contact"].all())
    assert out["episodes"] == 1.0 and out["end"] == 0.0 and out["still"] == 1.0


class _Blank(Transform):
    """Stands for the encoder's boxes: replaces ``obstacle_boxes`` with zeros."""

    def _call(self, td: TensorDictBase) -> TensorDictBase:
        return td.set("obstacle_boxes", torch.zeros_like(td["obstacle_boxes"]))

    def _reset(self, td: TensorDictBase, td_reset: TensorDictBase) -> TensorDictBase:
        return self._call(td_reset)


def test_keep_simulator_boxes_on_an_env_where_the_bar_hits_a_still_puck():
    """The bar's end sweeps into a puck left in its lane: end and swept contact steps, from the copied boxes."""
    env = keep_simulator_boxes(TransformedEnv(make_env("FetchMovingObstacle", 1, seed=0), _Blank()))
    td = env.reset()
    assert torch.equal(td["obstacle_boxes"], torch.zeros_like(td["obstacle_boxes"]))   # what the agent gets
    y = float(td[SIM_OBSTACLE_BOXES][0, 0, 1])
    td = env.transform(env.base_env.place(object_xy=np.array([[1.50, y]])))           # in its lane, clear of it
    roll = env.rollout(40, auto_reset=False, tensordict=td,
                       policy=TensorDictModule(lambda obs: torch.zeros(*obs.shape[:-1], 4), in_keys=["observation"],
                                               out_keys=["action"]), break_when_any_done=False)
    env.close()
    assert bool(roll["next", "contact"].any()), "the bar should reach the puck within 40 steps"
    assert torch.equal(roll["next", "obstacle_boxes"], torch.zeros_like(roll["next", "obstacle_boxes"]))
    out = contact_geometry(roll, TASK)["touched_failure"]
    assert out["episodes"] == 1.0 and out["end"] > 0.5 and out["swept"] > 0
