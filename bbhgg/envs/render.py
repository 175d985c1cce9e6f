"""Top-camera rendering of many simulations through one ``mujoco.Renderer``."""
from __future__ import annotations

import mujoco
import numpy as np

from bbhgg.envs.scene import CAMERA_NAME, FULL_GROUPS, PIXEL_GROUPS

__all__ = ["TopViewRenderer", "side_camera"]


class TopViewRenderer:
    """Renders the top view of rows of a batch of simulations of one model.

    The arm, the table and the floor are hidden (geom groups, see :mod:`bbhgg.envs.scene`), so the image shows
    the puck and the obstacles on a flat background. Only the puck's free joint and the mocap bodies change
    what is visible, so a frame needs the row's ``qpos`` and ``mocap_pos`` only: they are written into one
    scratch ``MjData``, kinematics run, and the frame is drawn.

    Each renderer draws into an offscreen buffer of its own image size, not the model's (``visual/global``
    ``offwidth`` x ``offheight``, 1024 x 1024 here, what the largest view may need): the frames are the same bit for
    bit, and llvmpipe spends less time per frame (``benchmarks/render_cost.py``).

    Args:
        model: the compiled task model.
        height: image height, pixels.
        width: image width, pixels.
        full: draw what a person would see (arm, table, goal site) instead of the agent's view.
        camera: another view than the top camera: a ``mujoco.MjvCamera`` (e.g. a free camera beside the table,
            :func:`side_camera`). Defaults to the top camera.

    Examples:
        >>> from bbhgg.envs.scene import build_model  # doctest: +SKIP
        >>> from bbhgg.envs.tasks import get_task  # doctest: +SKIP
        >>> model, _ = build_model(get_task("FetchPush"))  # doctest: +SKIP
        >>> r = TopViewRenderer(model, 64, 64)  # doctest: +SKIP
        >>> d = mujoco.MjData(model)  # doctest: +SKIP
        >>> r.render(d.qpos[None], d.mocap_pos[None]).shape  # doctest: +SKIP
        (1, 64, 64, 3)
    """

    def __init__(self, model: mujoco.MjModel, height: int, width: int, *, full: bool = False,
                 camera: mujoco.MjvCamera | None = None) -> None:
        self.model = model
        self.height, self.width = int(height), int(width)
        buffer = model.vis.global_
        saved = buffer.offwidth, buffer.offheight
        buffer.offwidth, buffer.offheight = self.width, self.height   # read once, by the context made here
        try:
            self._renderer = mujoco.Renderer(model, self.height, self.width)
        finally:
            buffer.offwidth, buffer.offheight = saved
        self._data = mujoco.MjData(model)
        self._option = mujoco.MjvOption()
        groups = FULL_GROUPS if full else PIXEL_GROUPS
        self._option.geomgroup[:] = 0
        for g in groups:
            self._option.geomgroup[g] = 1
        self._option.sitegroup[:] = 0
        if full:
            self._option.sitegroup[4] = 1
        self._camera = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, CAMERA_NAME) if camera is None else camera

    def render(self, qpos: np.ndarray, mocap_pos: np.ndarray, out: np.ndarray | None = None,
               site_pos: dict[int, np.ndarray] | None = None) -> np.ndarray:
        """Render one frame per row.

        Args:
            qpos: ``[n, nq]`` joint positions.
            mocap_pos: ``[n, nmocap, 3]`` mocap positions.
            out: optional ``[n, H, W, 3]`` uint8 array to write into.
            site_pos: optional ``{site_id: [n, 3]}`` site positions to show (e.g. the goal), for ``full`` views.

        Returns:
            ``[n, H, W, 3]`` uint8 frames, row 0 at the top of the image.
        """
        n = qpos.shape[0]
        if out is None:
            out = np.empty((n, self.height, self.width, 3), dtype=np.uint8)
        d, m = self._data, self.model
        saved = {} if site_pos is None else {s: m.site_pos[s].copy() for s in site_pos}
        for i in range(n):
            d.qpos[:] = qpos[i]
            d.mocap_pos[:] = mocap_pos[i]
            for s, p in (site_pos or {}).items():
                m.site_pos[s] = p[i]
            mujoco.mj_kinematics(m, d)
            mujoco.mj_camlight(m, d)
            self._renderer.update_scene(d, camera=self._camera, scene_option=self._option)
            self._renderer.render(out=out[i])
        for s, p in saved.items():
            m.site_pos[s] = p
        return out

    def close(self) -> None:
        self._renderer.close()


def side_camera(lookat, *, distance: float = 1.8, azimuth: float = 140.0, elevation: float = -30.0) -> mujoco.MjvCamera:
    """A free camera aimed at ``lookat`` (x, y, z), ``distance`` metres away, ``azimuth`` degrees about the
    vertical and ``elevation`` degrees down: by default from the table's far corner back at the robot, so the arm,
    the puck and the obstacles are all in view with ``lookat`` between the robot and the table centre (for
    :class:`TopViewRenderer`'s ``camera``).

    Examples:
        >>> cam = side_camera((1.05, 0.75, 0.5))
        >>> cam.type == mujoco.mjtCamera.mjCAMERA_FREE, float(cam.distance)
        (True, 1.8)
    """
    cam = mujoco.MjvCamera()
    cam.type = mujoco.mjtCamera.mjCAMERA_FREE
    cam.lookat[:] = lookat
    cam.distance, cam.azimuth, cam.elevation = float(distance), float(azimuth), float(elevation)
    return cam
