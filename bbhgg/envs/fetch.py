"""The batched Fetch push env with moving box obstacles (paper Tables III-IV), on ``mujoco.batch.Batch``."""
from __future__ import annotations

import os

import mujoco
import mujoco.batch
import numpy as np
import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Bounded, Categorical, Composite, Unbounded
from torchrl.envs import EnvBase

from bbhgg.envs._kinematics import boxes_overlap, mat2euler, quat_normalize, triangle_wave
from bbhgg.envs.camera import TopDownCamera
from bbhgg.envs.scene import SceneIds, build_model, settle_start_state
from bbhgg.envs.tasks import TaskSpec, get_task

__all__ = ["FetchObstacleEnv", "OBSERVATION_LAYOUT"]

#: The 25-D ``observation``, element by element (stock Fetch order; velocities are multiplied by the control dt).
OBSERVATION_LAYOUT: tuple[tuple[str, slice], ...] = (
    ("grip_pos", slice(0, 3)),         # grip site position, world metres
    ("object_pos", slice(3, 6)),       # puck site position
    ("object_rel_pos", slice(6, 9)),   # object_pos - grip_pos
    ("gripper_state", slice(9, 11)),   # finger joint positions (the gripper is blocked: always 0)
    ("object_rot", slice(11, 14)),     # puck Euler angles (gymnasium-robotics mat2euler), rad
    ("object_velp", slice(14, 17)),    # (puck linear velocity - grip linear velocity) * dt, world frame
    ("object_velr", slice(17, 20)),    # puck angular velocity * dt, world frame
    ("grip_velp", slice(20, 23)),      # grip site linear velocity * dt
    ("gripper_vel", slice(23, 25)),    # finger joint velocities * dt
)
OBS_DIM = 25
ACTION_SCALE = 0.05  # metres of mocap motion per unit action
_QUAT_DELTA = np.array([1.0, 0.0, 1.0, 0.0])



def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise ``np.cross(a, b)`` of ``[n, 3]`` arrays, the same products and differences (the same numbers)
    without ``np.cross``'s per-call axis handling, which costs more than the products at these sizes."""
    a0, a1, a2 = a[:, 0], a[:, 1], a[:, 2]
    b0, b1, b2 = b[:, 0], b[:, 1], b[:, 2]
    return np.stack([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0], axis=1)

class FetchObstacleEnv(EnvBase):
    """``n_envs`` independent simulations of one Fetch push task, stepped together on a thread pool.

    One ``MjModel``, ``n_envs`` rows of state in a persistent ``mujoco.batch.Batch``; every per-step
    computation (mocap control, obstacle motion, observations, boxes, collisions) is a numpy op over all envs.

    Step order, as in the authors' code: move the obstacles, set the mocap to the gripper body pose plus
    ``0.05 * action[:3]`` (``action[3]`` is ignored, the gripper is blocked), run ``n_substeps`` MuJoCo steps,
    zero the finger joints, observe.

    Output keys (each with the env's batch size in front):

    * ``observation`` ``[25]``: see :data:`OBSERVATION_LAYOUT`.
    * ``achieved_goal`` ``[3]``: puck position; ``desired_goal`` ``[3]``: goal.
    * ``object_box`` ``[4]`` and ``obstacle_boxes`` ``[n_obstacles, 4]``: ``(x, y, hx, hy)`` in table metres,
      sizes read from the model.
    * ``collision`` ``[1]``: 2-D box overlap of the puck with any obstacle, touching counts.
    * ``contact`` ``[1]``: a MuJoCo contact between the puck geom and any obstacle geom.
    * ``is_success`` ``[1]``: ``||achieved_goal - desired_goal|| < distance_threshold``.
    * ``pixels`` ``[H, W, 3]`` uint8 (with ``from_pixels=True``): top view, arm and table hidden.
    * ``reward`` ``[1]``: ``-1`` away from the goal, ``0`` within the threshold; ``truncated`` at the horizon,
      ``terminated`` never.

    Goals (the goal protocol of ``docs/transforms.md``): ``desired_goal`` is also in the env's state spec
    (``"desired_goal" in env.full_state_spec``). A reset draws the reset envs' goals and outputs them; every step
    computes ``reward`` and ``is_success`` against the ``desired_goal`` of the step's *input* tensordict (which
    TorchRL carries over from the previous output, so a transform that replaces ``desired_goal`` in a reset's
    output sets the goal of the episode), and outputs that goal again. A step input without ``desired_goal``
    keeps the goals of the previous step. A reset input may carry ``object_start`` ``[2]``, the puck centre
    ``(x, y)`` of each reset env (a NaN row: the env draws its own), placed after the env's own draws (which
    still consume the generator, so the other draws do not move).

    Args:
        task: a task name (see :func:`bbhgg.envs.task_names`) or a :class:`~bbhgg.envs.tasks.TaskSpec`.
        n_envs: number of simulations.

    Keyword Args:
        from_pixels (bool): also render ``pixels``. Defaults to False.
        pixel_size (int): image height and width. Defaults to 64.
        seed (int, optional): seed of the env's random generator. Defaults to None.
        nthread (int, optional): threads of the batch; defaults to ``min(n_envs, os.cpu_count())``.
        device: torch device of the outputs. Defaults to ``"cpu"``.

    Examples:
        >>> env = FetchObstacleEnv("FetchMovingObstacle", n_envs=4, seed=0)
        >>> td = env.rollout(3, break_when_any_done=False)
        >>> td["next", "obstacle_boxes"].shape
        torch.Size([4, 3, 1, 4])
    """

    batch_locked = True

    def __init__(self, task: str | TaskSpec, n_envs: int = 1, *, from_pixels: bool = False, pixel_size: int = 64,
                 seed: int | None = None, nthread: int | None = None, device: str | torch.device = "cpu") -> None:
        if not isinstance(n_envs, (int, np.integer)) or isinstance(n_envs, bool) or n_envs <= 0:
            raise ValueError(f"n_envs must be a positive integer, got {n_envs!r}")
        if from_pixels and (not isinstance(pixel_size, (int, np.integer)) or pixel_size <= 0):
            raise ValueError(f"pixel_size must be a positive integer, got {pixel_size!r}")
        if from_pixels and pixel_size > 1024:
            raise ValueError(f"pixel_size must be at most 1024, got {pixel_size}")
        super().__init__(device=device, batch_size=torch.Size([int(n_envs)]))
        self.task = get_task(task)
        self.n_envs = int(n_envs)
        self.from_pixels = bool(from_pixels)
        self.pixel_size = int(pixel_size)
        self.model, self.ids = build_model(self.task)
        start = settle_start_state(self.model, self.task, self.ids)
        self._start = {k: getattr(start, k).copy() for k in ("qpos", "qvel", "mocap_pos", "mocap_quat", "qacc_warmstart")}
        self.gripper_start = start.site_xpos[self.ids.grip_site].copy()
        nthread = min(self.n_envs, os.cpu_count() or 1) if nthread is None else int(nthread)
        self._batch = mujoco.batch.Batch(self.model, nsim=self.n_envs, nthread=nthread, persistent=True)
        b = self._batch
        # bind every field before the first call (a field bound later reads zero until the next call)
        self._qpos, self._qvel = b.bind("qpos"), b.bind("qvel")
        self._mocap_pos, self._mocap_quat = b.bind("mocap_pos"), b.bind("mocap_quat")
        self._warm, self._time = b.bind("qacc_warmstart"), b.bind("time")
        self._site_xpos, self._site_xmat = b.bind("site_xpos"), b.bind("site_xmat")
        self._xpos, self._xquat = b.bind("xpos"), b.bind("xquat")
        self._cvel, self._subtree_com = b.bind("cvel"), b.bind("subtree_com")
        self._sensordata = b.bind("sensordata")
        self._init_constants()
        self._rng = np.random.default_rng(seed)
        self._renderer = None
        self.camera = TopDownCamera(pos=self.task.camera_pos, fovy=self.task.camera_fovy, width=self.pixel_size,
                                    height=self.pixel_size, plane_z=self.task.table_top)
        self._make_specs()
        self._write_start_rows(np.arange(self.n_envs))
        b.forward()

    # -------------------------------------------------------------------------------------------------- set-up
    def _init_constants(self) -> None:
        t, ids, m = self.task, self.ids, self.model
        n, k = self.n_envs, t.n_obstacles
        self._k = np.zeros(n, dtype=np.int64)
        self._goal = np.zeros((n, 3))
        self.obstacle_half = np.array([m.geom_size[g][:2] for g in ids.obstacle_geoms]).reshape(k, 2)
        if t.puck.shape == "cylinder":
            self.object_half = np.full(2, m.geom_size[ids.puck_geom][0])
        else:
            self.object_half = m.geom_size[ids.puck_geom][:2].copy()
        self._moving = np.array([o.moving for o in t.obstacles], dtype=bool)
        self._axis = np.array([o.axis if o.moving else 0 for o in t.obstacles], dtype=np.int64)
        self._lo = np.array([o.travel[0] if o.moving else 0.0 for o in t.obstacles])
        self._width = np.array([o.travel[1] - o.travel[0] if o.moving else 1.0 for o in t.obstacles])
        self._s0 = np.zeros((n, k))      # path coordinate at step 0 (middle of the travel)
        self._vel = np.zeros((n, k))     # signed speed, m/s
        self._speed_grids = [np.asarray(o.speeds) for o in t.obstacles]
        self._mov_idx = np.flatnonzero(self._moving)
        self._obs_mocap = np.asarray(ids.obstacle_mocap, dtype=np.int64)
        self._sensor_adr = np.asarray(ids.contact_sensor_adr, dtype=np.int64)
        self._fingers_q = list(ids.finger_qpos)
        self._fingers_v = list(ids.finger_dof)

    def _make_specs(self) -> None:
        n, k, bs = self.n_envs, self.task.n_obstacles, self.batch_size
        f32 = torch.float32
        obs = {
            "observation": Unbounded((n, OBS_DIM), dtype=f32),
            "achieved_goal": Unbounded((n, 3), dtype=f32),
            "desired_goal": Unbounded((n, 3), dtype=f32),
            "object_box": Unbounded((n, 4), dtype=f32),
            "obstacle_boxes": Unbounded((n, k, 4), dtype=f32),
            "collision": Categorical(2, (n, 1), dtype=torch.bool),
            "contact": Categorical(2, (n, 1), dtype=torch.bool),
            "is_success": Categorical(2, (n, 1), dtype=torch.bool),
        }
        if self.from_pixels:
            s = self.pixel_size
            obs["pixels"] = Bounded(0, 255, (n, s, s, 3), dtype=torch.uint8)
        self.observation_spec = Composite(obs, shape=bs)
        self.action_spec = Bounded(-1.0, 1.0, (n, 4), dtype=f32)
        self.state_spec = Composite(desired_goal=Unbounded((n, 3), dtype=f32), shape=bs)
        self.reward_spec = Unbounded((n, 1), dtype=f32)
        self.done_spec = Composite(
            done=Categorical(2, (n, 1), dtype=torch.bool),
            terminated=Categorical(2, (n, 1), dtype=torch.bool),
            truncated=Categorical(2, (n, 1), dtype=torch.bool),
            shape=bs,
        )

    # -------------------------------------------------------------------------------------------- properties
    @property
    def horizon(self) -> int:
        return self.task.horizon

    @property
    def control_dt(self) -> float:
        return self.task.control_dt

    @property
    def n_obstacles(self) -> int:
        return self.task.n_obstacles

    @property
    def obstacle_speed(self) -> np.ndarray:
        """``[n_envs, n_obstacles]`` signed speeds of this episode along each obstacle's axis (0 if static)."""
        return self._vel.copy()

    @property
    def step_count(self) -> np.ndarray:
        return self._k.copy()

    @property
    def rng(self) -> np.random.Generator:
        """The env's numpy generator: starts, goals and obstacle speeds of every reset (seeded by ``set_seed``)."""
        return self._rng

    def rng_state(self) -> dict:
        """The generator's state (a JSON-serialisable dict; :meth:`set_rng_state` restores it).

        Examples:
            >>> env = FetchObstacleEnv("FetchPush", 1, seed=0)
            >>> state = env.rng_state()
            >>> a = env.reset()["desired_goal"]
            >>> env.set_rng_state(state)
            >>> bool((env.reset()["desired_goal"] == a).all())
            True
        """
        return self._rng.bit_generator.state

    def set_rng_state(self, state: dict) -> None:
        """Restore a state of :meth:`rng_state`."""
        self._rng.bit_generator.state = state

    # -------------------------------------------------------------------------------------------------- reset
    def _write_start_rows(self, rows: np.ndarray) -> None:
        for name, arr in (("qpos", self._qpos), ("qvel", self._qvel), ("mocap_pos", self._mocap_pos),
                          ("mocap_quat", self._mocap_quat), ("qacc_warmstart", self._warm)):
            arr[rows] = self._start[name]
        self._time[rows] = 0.0

    def sample_start_goal(self, m: int, rng: np.random.Generator | None = None) -> tuple[np.ndarray, np.ndarray]:
        """``m`` puck starts ``[m, 2]`` and desired goals ``[m, 3]`` from the task's distributions, as a reset
        draws them (with the env's generator by default). A learner that assigns starts and goals to envs in
        other processes (:class:`bbhgg.transforms.AssignedStartGoal`) draws its target pairs here.

        Examples:
            >>> env = FetchObstacleEnv("FetchMovingObstacle", 1, seed=0)
            >>> xy, goal = env.sample_start_goal(4, np.random.default_rng(0))
            >>> xy.shape, goal.shape, bool((abs(xy - (1.30, 0.93)) <= 0.02).all())
            ((4, 2), (4, 3), True)
        """
        t = self.task
        rng = self._rng if rng is None else rng
        centre, rng_ = np.asarray(t.start_centre), np.asarray(t.start_range)
        xy = centre + rng.uniform(-rng_, rng_, size=(m, 2))
        if t.start_min_gripper_dist > 0:
            grip = self.gripper_start[:2]
            bad = np.linalg.norm(xy - grip, axis=-1) < t.start_min_gripper_dist
            while bad.any():
                xy[bad] = centre + rng.uniform(-rng_, rng_, size=(int(bad.sum()), 2))
                bad = np.linalg.norm(xy - grip, axis=-1) < t.start_min_gripper_dist
        centres = np.asarray(t.goal_centres)
        pick = rng.integers(len(centres), size=m)
        goal = np.empty((m, 3))
        goal[:, :2] = centres[pick] + rng.uniform(-1, 1, size=(m, 2)) * np.asarray(t.goal_range)
        goal[:, 2] = t.puck_z
        return xy, goal

    def _sample_episode(self, rows: np.ndarray) -> None:
        t, rng, m = self.task, self._rng, len(rows)
        xy, goal = self.sample_start_goal(m, rng)
        a = self.ids.puck_qpos
        self._qpos[rows, a:a + 2] = xy
        self._qpos[rows, a + 2] = t.puck_z
        self._qpos[rows, a + 3:a + 7] = [1.0, 0.0, 0.0, 0.0]
        self._goal[rows] = goal
        # obstacles: a fresh speed and direction every episode, starting from the middle of the travel
        self._k[rows] = 0
        if len(self._mov_idx):
            direction = rng.choice([-1.0, 1.0], size=(m, 1)) * np.ones((1, len(self._mov_idx)))
            if t.opposite_directions:
                direction[:, 1::2] *= -1.0
            speeds = np.stack([rng.choice(self._speed_grids[j], size=m) for j in self._mov_idx], axis=1)
            self._vel[np.ix_(rows, self._mov_idx)] = direction * speeds
            self._s0[np.ix_(rows, self._mov_idx)] = 0.5 * self._width[self._mov_idx]
        self._place_obstacles(rows)

    def _place_obstacles(self, rows: np.ndarray | slice) -> None:
        if not len(self._mov_idx):
            return
        j = self._mov_idx
        k = self._k[rows][:, None]
        s = self._s0[rows][:, j] + self._vel[rows][:, j] * (k * self.task.control_dt)
        pos = self._lo[j] + triangle_wave(s, self._width[j])
        mp = self._mocap_pos[rows]  # fancy-indexed copy
        mp[:, self._obs_mocap[j], self._axis[j]] = pos
        self._mocap_pos[rows] = mp

    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs) -> TensorDictBase:
        rows = np.arange(self.n_envs)
        if tensordict is not None and "_reset" in tensordict.keys():
            mask = tensordict["_reset"].reshape(self.n_envs).cpu().numpy().astype(bool)
            rows = np.flatnonzero(mask)
        if len(rows):
            self._write_start_rows(rows)
            self._sample_episode(rows)
            start = None if tensordict is None else tensordict.get("object_start", None)
            if start is not None:
                self._place_object(start, rows)
            self._batch.forward(ids=rows)
        return self._observe(reward=False)

    def _place_object(self, start: torch.Tensor, rows: np.ndarray) -> None:
        """Put the puck of the reset ``rows`` at the reset input's ``object_start`` (NaN rows keep their draw)."""
        xy = np.asarray(start.detach().cpu(), dtype=np.float64)
        if xy.shape != (self.n_envs, 2):
            raise ValueError(f"object_start must have shape ({self.n_envs}, 2), got {xy.shape}")
        xy = xy[rows]
        given = ~np.isnan(xy).any(-1)
        if not np.isfinite(xy[given]).all():
            raise ValueError("object_start holds inf")
        rows, xy = rows[given], xy[given]
        if len(rows):
            a = self.ids.puck_qpos
            self._qpos[rows, a:a + 2] = xy
            self._qpos[rows, a + 2] = self.task.puck_z
            self._qpos[rows, a + 3:a + 7] = [1.0, 0.0, 0.0, 0.0]
            self._qvel[rows, self.ids.puck_dof:self.ids.puck_dof + 6] = 0.0

    # --------------------------------------------------------------------------------------------------- step
    def _check_action(self, action: torch.Tensor) -> np.ndarray:
        if not isinstance(action, torch.Tensor):
            raise TypeError(f"action must be a torch.Tensor, got {type(action).__name__}")
        if tuple(action.shape) != (self.n_envs, 4):
            raise ValueError(f"action must have shape ({self.n_envs}, 4), got {tuple(action.shape)}")
        a = action.detach().to("cpu", torch.float64).numpy()
        if not np.isfinite(a).all():
            raise ValueError("action contains NaN or inf; the simulation was not touched")
        return np.clip(a, -1.0, 1.0)

    def _take_goal(self, goal: torch.Tensor | None) -> None:
        """The step input's ``desired_goal`` becomes the goal of this step (rows that differ from the float32 goal
        last output; the others keep the env's float64 copy)."""
        if goal is None:
            return
        if tuple(goal.shape) != (self.n_envs, 3):
            raise ValueError(f"desired_goal must have shape ({self.n_envs}, 3), got {tuple(goal.shape)}")
        g = goal.detach().to("cpu", torch.float32).numpy()
        changed = (g != self._goal.astype(np.float32)).any(-1)
        if changed.any():
            if not np.isfinite(g[changed]).all():
                raise ValueError("desired_goal contains NaN or inf; the simulation was not touched")
            self._goal[changed] = g[changed]

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        a = self._check_action(tensordict["action"])
        self._take_goal(tensordict.get("desired_goal", None))
        self._k += 1
        self._place_obstacles(slice(None))
        g, rm = self.ids.gripper_body, self.ids.robot_mocap
        self._mocap_pos[:, rm] = self._xpos[:, g] + ACTION_SCALE * a[:, :3]
        self._mocap_quat[:, rm] = quat_normalize(self._xquat[:, g] + _QUAT_DELTA)
        # The forward stages run at the new state inside the step; zeroing the blocked fingers afterwards
        # changes the state exactly as the authors' code does (their extra mj_forward changes no state).
        self._batch.step(nstep=self.task.n_substeps, stage=mujoco.mjtStage.mjSTAGE_ACC)
        self._qpos[:, self._fingers_q] = 0.0
        return self._observe(reward=True)

    # ---------------------------------------------------------------------------------------------- observe
    def _site_velocity(self, site: int, body: int, root: int) -> np.ndarray:
        cvel = self._cvel[:, body]
        w, v = cvel[:, :3], cvel[:, 3:]
        return v + _cross(w, self._site_xpos[:, site] - self._subtree_com[:, root]), w

    def _observe(self, reward: bool) -> TensorDictBase:
        ids, dt = self.ids, self.task.control_dt
        grip = self._site_xpos[:, ids.grip_site]
        obj = self._site_xpos[:, ids.object_site]
        grip_v, _ = self._site_velocity(ids.grip_site, ids.gripper_body, ids.gripper_root)
        obj_v, obj_w = self._site_velocity(ids.object_site, ids.puck_body, ids.puck_body)
        rot = mat2euler(self._site_xmat[:, ids.object_site].reshape(-1, 3, 3))
        obs = np.concatenate([
            grip, obj, obj - grip, self._qpos[:, self._fingers_q], rot,
            (obj_v - grip_v) * dt, obj_w * dt, grip_v * dt, self._qvel[:, self._fingers_v] * dt,
        ], axis=1)
        object_box = np.concatenate([obj[:, :2], np.broadcast_to(self.object_half, (self.n_envs, 2))], axis=1)
        k = self.task.n_obstacles
        if k:
            centres = self._mocap_pos[:, self._obs_mocap, :2]
            boxes = np.concatenate([centres, np.broadcast_to(self.obstacle_half, (self.n_envs, k, 2))], axis=-1)
            collision = boxes_overlap(object_box[:, None], boxes).any(axis=1)
            contact = (self._sensordata[:, self._sensor_adr] > 0).any(axis=1)
        else:
            boxes = np.zeros((self.n_envs, 0, 4))
            collision = contact = np.zeros(self.n_envs, dtype=bool)
        dist = np.linalg.norm(obj - self._goal, axis=-1)
        success = dist < self.task.distance_threshold
        truncated = self._k >= self.task.horizon
        f32 = lambda x: torch.from_numpy(np.array(x, dtype=np.float32))  # noqa: E731 (copies read-only views)
        b = lambda x: torch.from_numpy(np.array(x, dtype=bool)).reshape(self.n_envs, 1)  # noqa: E731
        out = {
            "observation": f32(obs),
            "achieved_goal": f32(obj),
            "desired_goal": f32(self._goal),
            "object_box": f32(object_box),
            "obstacle_boxes": f32(boxes),
            "collision": b(collision),
            "contact": b(contact),
            "is_success": b(success),
            "done": b(truncated),
            "terminated": torch.zeros(self.n_envs, 1, dtype=torch.bool),
            "truncated": b(truncated),
        }
        if reward:
            out["reward"] = f32(success.astype(np.float32) - 1.0).reshape(self.n_envs, 1)
        if self.from_pixels:
            out["pixels"] = torch.from_numpy(self.render_pixels())
        # every value is a fresh tensor of the batch's shape made just above: no checks needed per step
        return TensorDict._new_unsafe(out, batch_size=self.batch_size, device=self.device)

    # --------------------------------------------------------------------------------------------- rendering
    def render_pixels(self, rows: np.ndarray | None = None) -> np.ndarray:
        """Top-camera frames ``[n, H, W, 3]`` uint8 of the current state (arm and table hidden)."""
        if self._renderer is None:
            from bbhgg.envs.render import TopViewRenderer

            self._renderer = TopViewRenderer(self.model, self.pixel_size, self.pixel_size)
        rows = np.arange(self.n_envs) if rows is None else np.asarray(rows)
        return self._renderer.render(self._qpos[rows], self._mocap_pos[rows])

    def render_scene(self, rows: np.ndarray | None = None, size: int = 256) -> np.ndarray:
        """What a person would see from the top camera: arm, table and goal marker visible."""
        from bbhgg.envs.render import TopViewRenderer

        rows = np.arange(self.n_envs) if rows is None else np.asarray(rows)
        r = TopViewRenderer(self.model, size, size, full=True)
        try:
            return r.render(self._qpos[rows], self._mocap_pos[rows], site_pos={self.ids.goal_site: self._goal[rows]})
        finally:
            r.close()

    # ------------------------------------------------------------------------------------------------- misc
    def place(self, object_xy: np.ndarray | None = None, obstacle_xy: np.ndarray | None = None,
              rows: np.ndarray | None = None) -> TensorDictBase:
        """Put the puck (at rest on the table) and/or the obstacles at given centres and observe, without stepping.

        For tests and figures: collision and contact cases are built this way. An obstacle placed here
        resumes its triangle wave at the next step (the wave is a function of the step count).

        Args:
            object_xy: ``[len(rows), 2]`` puck centres, or None to leave the puck.
            obstacle_xy: ``[len(rows), n_obstacles, 2]`` obstacle centres, or None.
            rows: the envs to change; all by default.

        Returns:
            The observation tensordict of all envs (as a reset returns it).
        """
        rows = np.arange(self.n_envs) if rows is None else np.asarray(rows)
        if object_xy is not None:
            a = self.ids.puck_qpos
            self._qpos[rows, a:a + 2] = object_xy
            self._qpos[rows, a + 2] = self.task.puck_z
            self._qpos[rows, a + 3:a + 7] = [1.0, 0.0, 0.0, 0.0]
            self._qvel[rows, self.ids.puck_dof:self.ids.puck_dof + 6] = 0.0
        if obstacle_xy is not None:
            mp = self._mocap_pos[rows]
            mp[:, self._obs_mocap, :2] = obstacle_xy
            self._mocap_pos[rows] = mp
        self._batch.forward(ids=rows)
        return self._observe(reward=False)

    def get_state(self) -> dict[str, np.ndarray]:
        """A copy of the simulation state rows (for tests and debugging)."""
        return {"qpos": self._qpos.copy(), "qvel": self._qvel.copy(), "mocap_pos": self._mocap_pos.copy(),
                "goal": self._goal.copy(), "k": self._k.copy(), "vel": self._vel.copy()}

    def _set_seed(self, seed: int | None) -> None:
        self._rng = np.random.default_rng(seed)

    def close(self, *, raise_if_closed: bool = True) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
        super().close(raise_if_closed=raise_if_closed)
