"""Task descriptions of the five Fetch push tasks (paper Tables II-IV; docs/design.md).

A :class:`TaskSpec` is plain data: the scene composer (:mod:`bbhgg.envs.scene`) builds the MuJoCo model from
it and the batched env (:class:`bbhgg.envs.FetchObstacleEnv`) samples starts, goals and obstacle motion
from it. Obstacle *sizes* live here once, as the half extents given to the model; everything downstream
reads them back from the compiled model (``model.geom_size``), never from a copy.

Decisions where the authors' code was engine-dependent (docs/design.md):

* obstacles move kinematically (mocap bodies) along an exact triangle wave between ``travel`` limits of
  their centre, with a fresh speed (from ``speeds``) and direction drawn every episode, starting from the
  middle of the travel;
* the gripper's start pose is explicit (``gripper_start``, the grip site in world metres), reached by
  settling the arm once when the model is built, with the puck and obstacles out of the way;
* the goal height is the puck's resting height (table top + puck half height).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

__all__ = ["PuckSpec", "ObstacleSpec", "TaskSpec", "TASKS", "get_task", "task_names"]

TABLE_TOP_Z = 0.40
RED = (1.0, 0.0, 0.0, 1.0)
OBSTACLE_COLOURS = ((0.0, 0.0, 1.0, 1.0), (0.5, 0.0, 0.5, 1.0), (0.8, 0.8, 0.0, 1.0))  # blue, purple, yellow


@dataclass(frozen=True)
class PuckSpec:
    """The pushed object.

    Attributes:
        shape: ``"cylinder"`` (size = radius, half height) or ``"box"`` (size = half extents x, y, z).
        size: MuJoCo geom size.
        mass: kg.
        friction: MuJoCo sliding, torsional, rolling friction.
        solref: contact solref, or None for MuJoCo's default.
        damping: free-joint damping.
    """

    shape: str = "cylinder"
    size: tuple[float, ...] = (0.04, 0.02)
    mass: float = 2.0
    friction: tuple[float, float, float] = (1.0, 0.005, 0.0001)
    solref: tuple[float, float] | None = None
    damping: float = 0.01

    @property
    def half_height(self) -> float:
        return self.size[1] if self.shape == "cylinder" else self.size[2]


@dataclass(frozen=True)
class ObstacleSpec:
    """A box obstacle resting on the table, static or moving along one axis.

    Attributes:
        pos: (x, y) of its centre; for a moving obstacle the coordinate along ``axis`` is ignored (it starts
            in the middle of ``travel``).
        half: half extents (x, y, z) given to the model.
        rgba: colour.
        axis: 0 (x) or 1 (y) for a moving obstacle, None for a static one.
        travel: (low, high) limits of the centre along ``axis``.
        speeds: the grid of speeds (m/s) one is drawn from per episode.
    """

    pos: tuple[float, float]
    half: tuple[float, float, float]
    rgba: tuple[float, float, float, float]
    axis: int | None = None
    travel: tuple[float, float] | None = None
    speeds: tuple[float, ...] = ()

    @property
    def moving(self) -> bool:
        return self.axis is not None


@dataclass(frozen=True)
class TaskSpec:
    """One task: scene, horizon, start and goal regions, obstacles.

    Attributes:
        name: registry name.
        horizon: episode length T (``truncated`` at T).
        timestep: MuJoCo timestep; the control dt is ``n_substeps * timestep``.
        puck: the pushed object.
        start_centre, start_range: puck start = centre + U(-range, range) per axis.
        goal_centres, goal_range: goal = one centre drawn uniformly + U(-range, range) per axis.
        obstacles: box obstacles, in the colour order blue, purple, yellow.
        opposite_directions: moving obstacles start in opposite directions (FetchDoubleObstacle).
        gripper_start: grip-site start position (world metres).
        base_qpos: the robot base slides (x, y, z).
        table_half: half extents of the table box (centred at (1.3, 0.75, 0.2)).
        table_friction, table_solref: contact parameters of the table (None: MuJoCo default).
        camera_pos, camera_fovy: the top camera (straight down, image right = +x, image up = +y).
        start_min_gripper_dist: resample puck starts closer than this (xy) to the gripper (stock FetchPush).
        solver_iterations: MuJoCo solver iterations.
        n_substeps: MuJoCo steps per env step.
        distance_threshold: success radius on the 3-D goal distance.
    """

    name: str
    horizon: int
    timestep: float
    puck: PuckSpec
    start_centre: tuple[float, float]
    start_range: tuple[float, float]
    goal_centres: tuple[tuple[float, float], ...]
    goal_range: tuple[float, float]
    gripper_start: tuple[float, float, float]
    obstacles: tuple[ObstacleSpec, ...] = ()
    opposite_directions: bool = False
    base_qpos: tuple[float, float, float] = (0.405, 0.48, 0.0)
    table_half: tuple[float, float, float] = (0.25, 0.25, 0.2)
    table_friction: tuple[float, float, float] | None = None
    table_solref: tuple[float, float] | None = None
    camera_pos: tuple[float, float, float] = (1.3, 0.75, 2.5)
    camera_fovy: float = 15.0
    start_min_gripper_dist: float = 0.0
    solver_iterations: int = 100
    n_substeps: int = 20
    distance_threshold: float = 0.05
    table_centre: tuple[float, float, float] = (1.3, 0.75, 0.2)
    description: str = field(default="", compare=False)

    @property
    def control_dt(self) -> float:
        return self.n_substeps * self.timestep

    @property
    def table_top(self) -> float:
        return self.table_centre[2] + self.table_half[2]

    @property
    def puck_z(self) -> float:
        """Resting height of the puck centre, also the goal height."""
        return self.table_top + self.puck.half_height

    @property
    def n_obstacles(self) -> int:
        return len(self.obstacles)


def _grid(lo: float, hi: float, n: int) -> tuple[float, ...]:
    return tuple(float(v) for v in np.linspace(lo, hi, n))


TASKS: dict[str, TaskSpec] = {}


def _register(spec: TaskSpec) -> TaskSpec:
    TASKS[spec.name] = spec
    return spec


_register(TaskSpec(
    name="FetchMovingObstacle",
    description="One blue bar sweeps the whole table width between the puck and the goal.",
    horizon=100, timestep=0.001,
    puck=PuckSpec(size=(0.045, 0.025), mass=2.0, damping=0.01),
    start_centre=(1.30, 0.93), start_range=(0.02, 0.02),
    goal_centres=((1.30, 0.57),), goal_range=(0.02, 0.02),
    gripper_start=(1.34, 1.05, 0.46),
    obstacles=(ObstacleSpec(pos=(1.30, 0.75), half=(0.09, 0.03, 0.025), rgba=OBSTACLE_COLOURS[0], axis=0,
                            travel=(1.14, 1.46), speeds=_grid(1.0, 1.5, 10)),),
))

_register(TaskSpec(
    name="FetchMovingCom",
    description="A slow blue bar plus two static walls (purple, yellow): the puck must go round the yellow wall.",
    horizon=100, timestep=0.002, solver_iterations=200,
    puck=PuckSpec(size=(0.04, 0.02), mass=50.0, solref=(0.01, 1.0), damping=0.001),
    start_centre=(1.10, 0.65), start_range=(0.02, 0.02),
    goal_centres=((1.40, 0.70),), goal_range=(0.03, 0.03),
    gripper_start=(1.01, 0.66, 0.51),
    table_solref=(0.01, 1.0),
    obstacles=(
        ObstacleSpec(pos=(1.395, 0.872), half=(0.09, 0.03, 0.025), rgba=OBSTACLE_COLOURS[0], axis=0,
                     travel=(1.33, 1.46), speeds=_grid(0.3, 0.5, 20)),
        ObstacleSpec(pos=(1.30, 0.51), half=(0.30, 0.02, 0.04), rgba=OBSTACLE_COLOURS[1]),
        ObstacleSpec(pos=(1.185, 0.68), half=(0.02, 0.15, 0.04), rgba=OBSTACLE_COLOURS[2]),
    ),
))

_register(TaskSpec(
    name="FetchDoubleObstacle",
    description="Two bars (blue, purple) sweep the table in opposite directions.",
    horizon=100, timestep=0.002,
    puck=PuckSpec(size=(0.04, 0.02), mass=2.0, damping=0.01),
    start_centre=(1.30, 0.94), start_range=(0.02, 0.02),
    goal_centres=((1.30, 0.565),), goal_range=(0.02, 0.015),
    gripper_start=(1.30, 1.05, 0.46),
    opposite_directions=True,
    obstacles=(
        ObstacleSpec(pos=(1.30, 0.66), half=(0.10, 0.02, 0.035), rgba=OBSTACLE_COLOURS[0], axis=0,
                     travel=(1.15, 1.45), speeds=_grid(0.6, 1.1, 30)),
        ObstacleSpec(pos=(1.30, 0.84), half=(0.10, 0.02, 0.035), rgba=OBSTACLE_COLOURS[1], axis=0,
                     travel=(1.15, 1.45), speeds=_grid(0.6, 1.1, 30)),
    ),
))

_register(TaskSpec(
    name="FetchSlideObstacle",
    description="A low-friction table; the puck must be slid past a tall wall sweeping along y to a far corner.",
    horizon=50, timestep=0.002,
    puck=PuckSpec(size=(0.055, 0.02), mass=2.0, friction=(0.12, 0.005, 0.0001), solref=(0.01, 1.0), damping=0.01),
    start_centre=(1.11, 0.75), start_range=(0.02, 0.05),
    goal_centres=((1.65, 1.12), (1.65, 0.38)), goal_range=(0.08, 0.05),
    gripper_start=(1.00, 0.75, 0.425),
    base_qpos=(0.05, 0.48, 0.0),
    table_half=(0.625, 0.45, 0.2), table_friction=(0.12, 0.005, 0.0001), table_solref=(0.01, 1.0),
    camera_pos=(1.45, 0.75, 4.0),
    obstacles=(ObstacleSpec(pos=(1.26, 0.75), half=(0.04, 0.17, 0.10), rgba=OBSTACLE_COLOURS[0], axis=1,
                            travel=(0.48, 1.02), speeds=_grid(0.9, 1.2, 30)),),
))

_register(TaskSpec(
    name="FetchPush",
    description="Stock Fetch push (box puck, no obstacle): a sanity task.",
    horizon=50, timestep=0.002,
    puck=PuckSpec(shape="box", size=(0.025, 0.025, 0.025), mass=2.0, damping=0.01),
    start_centre=(1.342, 0.749), start_range=(0.15, 0.15), start_min_gripper_dist=0.1,
    goal_centres=((1.342, 0.749),), goal_range=(0.15, 0.15),
    gripper_start=(1.342, 0.749, 0.425),
    table_half=(0.25, 0.35, 0.2),
))


def task_names() -> list[str]:
    """Names of the registered tasks."""
    return list(TASKS)


def get_task(name: str | TaskSpec) -> TaskSpec:
    """Look a task up by name (a :class:`TaskSpec` passes through).

    Raises:
        KeyError: for an unknown name, listing the known ones.
    """
    if isinstance(name, TaskSpec):
        return name
    try:
        return TASKS[name]
    except KeyError:
        raise KeyError(f"unknown task {name!r}; known tasks: {', '.join(TASKS)}") from None
