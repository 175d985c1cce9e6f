"""Scene composition with PyMJCF: table, puck, obstacles, goal site, camera and lights around the Fetch robot.

The robot is the gymnasium-robotics Fetch model (``assets/fetch/fetch_robot.xml``), unchanged apart from being
merged into one file. Geom groups encode what the top camera sees:

====== ====================================================
group  contents
====== ====================================================
0      puck and obstacles (seen in ``pixels``)
1      the robot (hidden in ``pixels``)
2      table and floor (hidden in ``pixels``)
3      mocap crosshair geoms (never drawn)
5      flat background plane (only in ``pixels``)
====== ====================================================

Every light has ``castshadow="false"``, the shadow map is off and there is no skybox (docs/design.md, "Tasks"): a
64 x 64 top view then costs under a millisecond on llvmpipe.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np

from bbhgg.envs.tasks import RED, TaskSpec

__all__ = ["SceneIds", "build_model", "ROBOT_XML", "CAMERA_NAME"]

ROBOT_XML = Path(__file__).parent / "assets" / "fetch" / "fetch_robot.xml"
CAMERA_NAME = "cam_top"
BACKGROUND_RGBA = (0.44, 0.85, 0.56, 1.0)  # the original perception background (its skybox colour)
PIXEL_GROUPS = (0, 5)
FULL_GROUPS = (0, 1, 2)


@dataclass(frozen=True)
class SceneIds:
    """Indices into the compiled model that the env needs every step."""

    grip_site: int
    object_site: int
    goal_site: int
    gripper_body: int
    gripper_root: int
    puck_body: int
    puck_geom: int
    puck_qpos: int  # first qpos address of the puck's free joint
    puck_dof: int
    finger_qpos: tuple[int, int]
    finger_dof: tuple[int, int]
    robot_mocap: int
    obstacle_mocap: tuple[int, ...]
    obstacle_geoms: tuple[int, ...]
    contact_sensor_adr: tuple[int, ...]
    camera: int
    base_qpos: tuple[int, int, int]


def _compose(task: TaskSpec):
    from dm_control import mjcf  # imported here: it reads MUJOCO_GL on import

    root = mjcf.from_path(str(ROBOT_XML))
    root.model = task.name
    root.option.timestep = task.timestep
    root.option.iterations = task.solver_iterations
    root.visual.quality.shadowsize = 0
    root.visual.headlight.active = 0
    root.visual.get_children("global").offwidth = 1024
    root.visual.get_children("global").offheight = 1024

    # The robot: every robot geom in group 1, the mocap crosshair in group 3.
    for body in root.worldbody.get_children("body"):
        group = 3 if body.mocap else 1
        for geom in body.find_all("geom"):
            geom.group = group
    flat = root.asset.add("material", name="flat", specular=0, shininess=0, reflectance=0)

    wb = root.worldbody
    wb.add("light", name="light0", directional=True, castshadow=False, pos=[0, 0, 4], dir=[0, 0, -1],
           ambient=[0.2] * 3, diffuse=[0.8] * 3, specular=[0.0] * 3)
    wb.add("geom", name="floor0", type="plane", pos=[0.8, 0.75, 0], size=[2.0, 2.0, 1], rgba=[0.2, 0.2, 0.2, 1],
           group=2, condim=3)
    wb.add("geom", name="background", type="plane", pos=[task.table_centre[0], task.table_centre[1],
           task.table_top - 0.002], size=[3.0, 3.0, 1], rgba=BACKGROUND_RGBA, material=flat, group=5,
           contype=0, conaffinity=0)
    table = wb.add("body", name="table0", pos=list(task.table_centre))
    tkw = {}
    if task.table_friction is not None:
        tkw["friction"] = list(task.table_friction)
    if task.table_solref is not None:
        tkw["solref"] = list(task.table_solref)
    table.add("geom", name="table0", type="box", size=list(task.table_half), mass=2000,
              rgba=[0.93, 0.93, 0.93, 1], group=2, **tkw)

    p = task.puck
    puck = wb.add("body", name="object0", pos=[task.start_centre[0], task.start_centre[1], task.puck_z])
    puck.add("joint", name="object0:joint", type="free", damping=p.damping)
    pkw = {"solref": list(p.solref)} if p.solref is not None else {}
    puck_geom = puck.add("geom", name="object0", type=p.shape, size=list(p.size), mass=p.mass, condim=3,
                         friction=list(p.friction), rgba=list(RED), material=flat, group=0, **pkw)
    puck.add("site", name="object0", pos=[0, 0, 0], size=[0.02] * 3, rgba=[1, 0, 0, 0], group=4)

    wb.add("site", name="target0", pos=[task.goal_centres[0][0], task.goal_centres[0][1], task.puck_z],
           size=[0.02] * 3, rgba=[1, 0, 0, 0.6], type="sphere", group=4)

    for i, ob in enumerate(task.obstacles):
        pos = list(ob.pos) + [task.table_top + ob.half[2]]
        if ob.moving:
            pos[ob.axis] = 0.5 * (ob.travel[0] + ob.travel[1])
        body = wb.add("body", name=f"obstacle{i}", mocap=True, pos=pos)
        geom = body.add("geom", name=f"obstacle{i}", type="box", size=list(ob.half), rgba=list(ob.rgba),
                        material=flat, group=0, condim=3)
        root.sensor.add("contact", name=f"contact{i}", geom1=puck_geom, geom2=geom, data="found", num=1)

    cx, cy, cz = task.camera_pos
    wb.add("camera", name=CAMERA_NAME, pos=[cx, cy, cz], xyaxes=[1, 0, 0, 0, 1, 0], fovy=task.camera_fovy)
    return root


def build_model(task: TaskSpec) -> tuple[mujoco.MjModel, SceneIds]:
    """Compile the task's scene.

    Args:
        task: the task description.

    Returns:
        The model and the indices the env uses.

    Examples:
        >>> from bbhgg.envs.tasks import get_task
        >>> model, ids = build_model(get_task("FetchMovingObstacle"))
        >>> model.nmocap, len(ids.obstacle_geoms)
        (2, 1)
    """
    root = _compose(task)
    model = mujoco.MjModel.from_xml_string(root.to_xml_string(), root.get_assets())
    return model, scene_ids(model, task)


def scene_ids(model: mujoco.MjModel, task: TaskSpec) -> SceneIds:
    def nid(kind, name):
        i = mujoco.mj_name2id(model, kind, name)
        if i < 0:
            raise KeyError(f"{name!r} not in the model")
        return int(i)

    obj = mujoco.mjtObj
    fingers = [nid(obj.mjOBJ_JOINT, f"robot0:{s}_gripper_finger_joint") for s in ("l", "r")]
    puck_joint = nid(obj.mjOBJ_JOINT, "object0:joint")
    gripper = nid(obj.mjOBJ_BODY, "robot0:gripper_link")
    obstacle_bodies = [nid(obj.mjOBJ_BODY, f"obstacle{i}") for i in range(task.n_obstacles)]
    sensors = [nid(obj.mjOBJ_SENSOR, f"contact{i}") for i in range(task.n_obstacles)]
    base = [nid(obj.mjOBJ_JOINT, f"robot0:slide{i}") for i in range(3)]
    return SceneIds(
        grip_site=nid(obj.mjOBJ_SITE, "robot0:grip"),
        object_site=nid(obj.mjOBJ_SITE, "object0"),
        goal_site=nid(obj.mjOBJ_SITE, "target0"),
        gripper_body=gripper,
        gripper_root=int(model.body_rootid[gripper]),
        puck_body=nid(obj.mjOBJ_BODY, "object0"),
        puck_geom=nid(obj.mjOBJ_GEOM, "object0"),
        puck_qpos=int(model.jnt_qposadr[puck_joint]),
        puck_dof=int(model.jnt_dofadr[puck_joint]),
        finger_qpos=tuple(int(model.jnt_qposadr[j]) for j in fingers),
        finger_dof=tuple(int(model.jnt_dofadr[j]) for j in fingers),
        robot_mocap=int(model.body_mocapid[nid(obj.mjOBJ_BODY, "robot0:mocap")]),
        obstacle_mocap=tuple(int(model.body_mocapid[b]) for b in obstacle_bodies),
        obstacle_geoms=tuple(nid(obj.mjOBJ_GEOM, f"obstacle{i}") for i in range(task.n_obstacles)),
        contact_sensor_adr=tuple(int(model.sensor_adr[s]) for s in sensors),
        camera=nid(obj.mjOBJ_CAMERA, CAMERA_NAME),
        base_qpos=tuple(int(model.jnt_qposadr[j]) for j in base),
    )


def settle_start_state(model: mujoco.MjModel, task: TaskSpec, ids: SceneIds, *, rounds: int = 8,
                       steps_per_round: int = 20) -> mujoco.MjData:
    """Bring the arm to the task's explicit gripper start pose and return that state.

    The puck and the obstacles are parked far away while the arm settles, so the start pose never depends on
    an arm passing a wall. The mocap target is corrected between rounds by the remaining error of the grip
    site, so the grip site ends within a millimetre of ``task.gripper_start``.
    """
    data = mujoco.MjData(model)
    for j, v in zip(ids.base_qpos, task.base_qpos):
        data.qpos[j] = v
    park = np.array([0.3, 0.3, 5.0])
    data.qpos[ids.puck_qpos:ids.puck_qpos + 3] = park
    for k, m in enumerate(ids.obstacle_mocap):
        data.mocap_pos[m] = park + [0.5 * (k + 1), 0, 0]
    mujoco.mj_forward(model, data)
    # reset the weld to zero offset (gym's reset_mocap_welds) and start the mocap at the gripper body
    model.eq_data[:, 3:10] = [0, 0, 0, 1, 0, 0, 0]
    target = np.asarray(task.gripper_start, dtype=float)
    mocap = data.xpos[ids.gripper_body] + (target - data.site_xpos[ids.grip_site])
    data.mocap_quat[ids.robot_mocap] = [1.0, 0.0, 1.0, 0.0] / np.sqrt(2.0)
    for _ in range(rounds):
        data.mocap_pos[ids.robot_mocap] = mocap
        for _ in range(steps_per_round):
            data.qpos[ids.puck_qpos:ids.puck_qpos + 3] = park
            data.qvel[ids.puck_dof:ids.puck_dof + 6] = 0
            mujoco.mj_step(model, data, task.n_substeps)
            for q in ids.finger_qpos:
                data.qpos[q] = 0.0
            mujoco.mj_forward(model, data)
        mocap = mocap + (target - data.site_xpos[ids.grip_site])
    # un-park: obstacles back at their model positions, the puck at its start centre
    for m_id in ids.obstacle_mocap:
        data.mocap_pos[m_id] = model.body_pos[int(np.flatnonzero(model.body_mocapid == m_id)[0])]
    data.qpos[ids.puck_qpos:ids.puck_qpos + 7] = model.qpos0[ids.puck_qpos:ids.puck_qpos + 7]
    data.qvel[:] = 0.0
    data.time = 0.0
    mujoco.mj_forward(model, data)
    return data
