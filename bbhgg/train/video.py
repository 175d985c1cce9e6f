"""Videos of test episodes: the top camera with the boxes the agent receives, beside a side view of the arm.

:class:`EpisodeRecorder` wraps the acting policy of a rollout and keeps, at every step, the simulation state of
the first few envs (what the renderer needs: joint and mocap positions, the goal); :func:`render_episodes` draws
them afterwards, one episode after another: on the left the top camera (the agent's view, larger) with the
``object_box`` (yellow) and ``obstacle_boxes`` (red) the agent received that step, the simulator's obstacle boxes
in white where the rollout kept them (:func:`~bbhgg.train.contacts.keep_simulator_boxes`) and the goal (a cyan
cross); on the right a side view of the arm. The frame's border says how the episode ended: green a success
without a puck-obstacle contact, yellow a success with contacts, red a failure. :func:`write_video` writes a
``.gif`` (Pillow) or an ``.mp4`` (imageio with imageio-ffmpeg).
"""
from __future__ import annotations

import copy
import dataclasses
from pathlib import Path

import numpy as np
import torch
from tensordict import TensorDictBase
from torchrl.envs import EnvBase

__all__ = ["EpisodeRecorder", "render_episodes", "write_video", "VideoError"]

_BORDER = {"clean": (40, 200, 70), "touched": (240, 200, 40), "failed": (220, 40, 40)}
_OBJECT, _OBSTACLE, _SIM, _GOAL = (255, 230, 0), (255, 60, 60), (255, 255, 255), (0, 230, 255)


class VideoError(RuntimeError):
    """A video that cannot be written (the format's writer is not installed, or the file cannot be written)."""


def _base(env: EnvBase):
    return env.base_env if hasattr(env, "base_env") else env


class EpisodeRecorder:
    """A policy that acts as ``policy`` and keeps the simulation state of envs ``0 .. episodes - 1`` at each step.

    Pass it as the rollout's policy; after the rollout call :meth:`finish` once to keep the state after the last
    step too. Then :attr:`qpos` ``[episodes, T + 1, nq]``, :attr:`mocap_pos` and :attr:`goal` hold what
    :func:`render_episodes` draws.

    Args:
        env: the rollout's env (a :class:`~bbhgg.envs.FetchObstacleEnv`, or a ``TransformedEnv`` over one).
        policy: the acting policy.
        episodes: how many envs (the first ones) to keep.

    Examples:
        >>> from bbhgg.envs import make_env
        >>> env = make_env("FetchPush", 3, seed=0)
        >>> rec = EpisodeRecorder(env, lambda td: td.set("action", torch.zeros(3, 4)), episodes=2)
        >>> td = env.rollout(5, rec)
        >>> rec.finish(); rec.qpos.shape[:2]
        (2, 6)
    """

    def __init__(self, env: EnvBase, policy, episodes: int) -> None:
        self.env, self.policy = env, policy
        self.rows = np.arange(min(int(episodes), _base(env).n_envs))
        self._states: list[dict[str, np.ndarray]] = []

    def _keep(self) -> None:
        s = _base(self.env).get_state()
        self._states.append({k: s[k][self.rows] for k in ("qpos", "mocap_pos", "goal")})

    def __call__(self, td: TensorDictBase) -> TensorDictBase:
        self._keep()
        return self.policy(td)

    def finish(self) -> None:
        """Keep the state after the rollout's last step (call once, after the rollout)."""
        self._keep()

    def _stacked(self, key: str) -> np.ndarray:
        return np.stack([s[key] for s in self._states], axis=1)

    @property
    def qpos(self) -> np.ndarray:
        return self._stacked("qpos")

    @property
    def mocap_pos(self) -> np.ndarray:
        return self._stacked("mocap_pos")

    @property
    def goal(self) -> np.ndarray:
        return self._stacked("goal")


def _boxes_at(td: TensorDictBase, key: str, rows: np.ndarray) -> torch.Tensor | None:
    """``td``'s ``key`` at each step's input and, last, after the last step: ``[rows, T + 1, ..., 4]``."""
    if key not in td.keys() or ("next", key) not in td.keys(True):
        return None
    return torch.cat([td[key][rows], td["next", key][rows, -1:]], dim=1)


def _rect_pixels(camera, boxes: np.ndarray) -> np.ndarray:
    """Table-metre boxes ``[..., 4]`` -> pixel rectangles ``[..., 4]`` (left, top, right, bottom) on ``camera``."""
    lo = camera.world_to_pixel(boxes[..., :2] + boxes[..., 2:] * np.array([-1.0, 1.0]))     # top left: -x, +y
    hi = camera.world_to_pixel(boxes[..., :2] + boxes[..., 2:] * np.array([1.0, -1.0]))
    return np.concatenate([lo, hi], axis=-1)


def render_episodes(env: EnvBase, td: TensorDictBase, recorder: EpisodeRecorder, *, size: int = 256) -> np.ndarray:
    """The frames of the recorded episodes, one after another: ``[episodes * (T + 1), size, 2 * size, 3]`` uint8.

    Args:
        env: the rollout's env.
        td: the rollout ``[n_envs, T]`` (its ``object_box`` and ``obstacle_boxes``, the agent's, are drawn).
        recorder: the :class:`EpisodeRecorder` the rollout acted through, :meth:`~EpisodeRecorder.finish` called.

    Keyword Args:
        size (int): the height of a frame and the width of each of its two views, pixels. Defaults to 256.

    Examples:
        >>> from bbhgg.envs import make_env
        >>> env = make_env("FetchMovingObstacle", 2, seed=0)
        >>> rec = EpisodeRecorder(env, lambda td: td.set("action", torch.zeros(2, 4)), episodes=1)
        >>> td = env.rollout(3, rec); rec.finish()
        >>> render_episodes(env, td, rec, size=64).shape
        (4, 64, 128, 3)
    """
    from PIL import Image, ImageDraw

    from bbhgg.envs.render import TopViewRenderer, side_camera

    base = _base(env)
    rows = recorder.rows
    qpos, mocap, goal = recorder.qpos, recorder.mocap_pos, recorder.goal
    k, steps = qpos.shape[:2]
    model = copy.deepcopy(base.model)            # the goal site is moved per frame on this copy, not the env's model
    task = base.task
    top = TopViewRenderer(model, size, size)
    centre = (task.table_centre[0] - 0.25, task.table_centre[1], task.table_top + 0.1)
    side = TopViewRenderer(model, size, size, full=True, camera=side_camera(centre))
    try:
        flat = lambda a: a.reshape(k * steps, *a.shape[2:])                     # noqa: E731
        left = top.render(flat(qpos), flat(mocap))
        right = side.render(flat(qpos), flat(mocap), site_pos={base.ids.goal_site: flat(goal)})
    finally:
        top.close()
        side.close()
    camera = dataclasses.replace(base.camera, width=size, height=size)
    drawn = {}
    for key in ("sim_obstacle_boxes", "obstacle_boxes", "object_box"):
        b = _boxes_at(td, key, rows)
        if b is not None:
            b = b.cpu().double().numpy()
            drawn[key] = _rect_pixels(camera, b if b.ndim == 4 else b[:, :, None]).reshape(k * steps, -1, 4)
    goal_uv = camera.world_to_pixel(flat(goal)[:, :2])
    nxt = td["next"]
    success = nxt["is_success"][rows, -1, 0].cpu().numpy()
    contacts = nxt["contact"][rows, :, 0].sum(-1).cpu().numpy()
    frames = np.empty((k * steps, size, 2 * size, 3), dtype=np.uint8)
    colours = {"sim_obstacle_boxes": (_SIM, 1), "obstacle_boxes": (_OBSTACLE, 2), "object_box": (_OBJECT, 2)}
    for i in range(k * steps):
        ep, t = divmod(i, steps)
        img = Image.fromarray(np.concatenate([left[i], right[i]], axis=1))
        draw = ImageDraw.Draw(img)
        for key, rects in drawn.items():
            colour, width = colours[key]
            for x0, y0, x1, y1 in rects[i]:
                if max(abs(x0), abs(x1), abs(y0), abs(y1)) < 8 * size:          # a puck not seen: far away
                    draw.rectangle([x0, y0, x1, y1], outline=colour, width=width)
        gx, gy = goal_uv[i]
        draw.line([gx - 5, gy, gx + 5, gy], fill=_GOAL, width=2)
        draw.line([gx, gy - 5, gx, gy + 5], fill=_GOAL, width=2)
        outcome = "failed" if not success[ep] else ("clean" if contacts[ep] == 0 else "touched")
        draw.rectangle([0, 0, 2 * size - 1, size - 1], outline=_BORDER[outcome], width=max(3, size // 64))
        label = {"clean": "success", "touched": f"success, {int(contacts[ep])} contact steps",
                 "failed": "failure"}[outcome]
        draw.text((size + 8, 6), f"episode {ep + 1}/{k}  step {t}/{steps - 1}  {label}", fill=(255, 255, 255))
        frames[i] = np.asarray(img)
    return frames


def write_video(path: str | Path, frames: np.ndarray, fps: float) -> Path:
    """Write ``frames`` ``[n, H, W, 3]`` uint8 as ``path``: ``.gif`` with Pillow, ``.mp4`` with imageio and
    imageio-ffmpeg (``pip install imageio imageio-ffmpeg``).

    Raises:
        VideoError: another suffix, an ``.mp4`` without imageio-ffmpeg, or the file cannot be written (one line).

    Examples:
        >>> import tempfile
        >>> frames = np.arange(3, dtype=np.uint8)[:, None, None, None].repeat(8, 1).repeat(8, 2).repeat(3, 3) * 80
        >>> p = write_video(Path(tempfile.mkdtemp()) / "x.gif", frames, fps=25)
        >>> from PIL import Image
        >>> Image.open(p).n_frames
        3
    """
    path = Path(path)
    suffix = path.suffix.lower()
    try:
        if suffix == ".gif":
            from PIL import Image

            images = [Image.fromarray(f) for f in frames]
            # every frame whole (no delta frames), so a reader counts each one
            images[0].save(path, save_all=True, append_images=images[1:], duration=max(20, int(round(1000 / fps))),
                           loop=0, optimize=False, disposal=1)
        elif suffix == ".mp4":
            try:
                import imageio.v2 as imageio
                import imageio_ffmpeg  # noqa: F401
            except ImportError:
                raise VideoError(f"cannot write {path}: an .mp4 needs imageio and imageio-ffmpeg (pip install "
                                 f"imageio imageio-ffmpeg); give a .gif path instead") from None
            with imageio.get_writer(path, fps=fps, codec="libx264", macro_block_size=16) as w:
                for f in frames:
                    w.append_data(f)
        else:
            raise VideoError(f"cannot write {path}: a video is a .gif or an .mp4, got {suffix or 'no suffix'!r}")
    except OSError as e:
        raise VideoError(f"cannot write {path}: {e.strerror or e}") from None
    return path
