"""The state extension of eq. 13: per-obstacle position, velocity, distances and angle to the puck.

``obstacle_features`` ``[n_obstacles * F]`` is laid out obstacle by obstacle (the order of ``obstacle_boxes``:
blue, purple, yellow), each obstacle's ``F`` numbers as :data:`OBSTACLE_FEATURE_LAYOUT` (``F = 11``, the
default ``angle="sincos"``) or :data:`OBSTACLE_FEATURE_LAYOUT_DEGREES` (``F = 10``, ``angle="degrees"``, the
paper's raw angle). Obstacle ``i``'s entry ``name`` sits at ``i * F + slice``. All positions and distances
are in the units of the boxes (table metres; docs/design.md), velocities in those units per second.

Differences from the authors' ``ObsExtPAV`` (reference note §4.2), all deliberate:

* the order within an obstacle is (pos, vel, min_dist, corners, angle) instead of (min_dist, corners, pos,
  angle, vel); the policy and its normaliser do not care about the order;
* the angle is ``(sin, cos)`` by default: the raw degrees jump from 359 to 0 when an obstacle passes to the
  right of the puck;
* there is no "puck not visible" code (distances 1000, angle -1): an invisible puck is the perception's
  business, before ``object_box`` is written (:class:`~bbhgg.transforms.SlotsToBoxes` puts it at
  ``NOT_VISIBLE_BOX``, ~140 m from every obstacle);
* optionally (``max_distance``, not in the paper) the five distances are capped. A sentinel ~140 m away (or the
  authors' 1000) in even a few per cent of the frames (a puck pushed off the table) makes the running
  normaliser's std of every distance tens of metres (40-70 m measured), so that the distances of the frames that
  matter, a few centimetres to a few decimetres, all normalise to the same number; with a cap of about the
  table's size an unseen puck reads as "far from everything" and the std stays on the scale of the table
  (``benchmarks/state_agreement.py``).
"""
from __future__ import annotations

import math

import numpy as np
import torch
from tensordict import TensorDictBase
from tensordict.utils import NestedKey
from torchrl.data import Composite, TensorSpec, Unbounded
from torchrl.envs import Transform


__all__ = ["ObstacleStateExtension", "obstacle_features", "feature_size", "OBSTACLE_FEATURE_LAYOUT",
           "OBSTACLE_FEATURE_LAYOUT_DEGREES"]

#: One obstacle's 11 numbers in ``obstacle_features`` (``angle="sincos"``), offsets within the obstacle's block.
OBSTACLE_FEATURE_LAYOUT: tuple[tuple[str, slice], ...] = (
    ("pos", slice(0, 2)),          # obstacle centre (x, y)
    ("vel", slice(2, 4)),          # (centre_t - centre_{t-1}) / dt; 0 at the first observation after a reset
    ("min_dist", slice(4, 5)),     # Euclidean gap between puck box and obstacle box; 0 if they overlap or touch
    ("corner_dist", slice(5, 9)),  # puck centre to the corners left-up, left-down, right-up, right-down
    ("angle", slice(9, 11)),       # sin, cos of atan2(obst_y - puck_y, obst_x - puck_x)
)
#: One obstacle's 10 numbers with ``angle="degrees"``: as above, the angle as the paper's raw degrees.
OBSTACLE_FEATURE_LAYOUT_DEGREES: tuple[tuple[str, slice], ...] = OBSTACLE_FEATURE_LAYOUT[:4] + (
    ("angle_deg", slice(9, 10)),   # atan2(obst_y - puck_y, obst_x - puck_x) in degrees, in [0, 360)
)
_ANGLES = ("sincos", "degrees")


def feature_size(angle: str = "sincos") -> int:
    """Numbers per obstacle: 11 for ``"sincos"``, 10 for ``"degrees"``.

    Args:
        angle: ``"sincos"`` or ``"degrees"``.

    Examples:
        >>> feature_size(), feature_size("degrees")
        (11, 10)
    """
    if angle not in _ANGLES:
        raise ValueError(f"angle must be one of {_ANGLES}, got {angle!r}")
    return 11 if angle == "sincos" else 10


_CORNER_SIGNS: dict[tuple[torch.dtype, torch.device], torch.Tensor] = {}


def _corner_signs(like: torch.Tensor) -> torch.Tensor:
    """``[4, 2]`` signs of (hx, hy) for the corners left-up, left-down, right-up, right-down."""
    key = (like.dtype, like.device)
    if key not in _CORNER_SIGNS:
        _CORNER_SIGNS[key] = torch.tensor([[-1.0, 1.0], [-1.0, -1.0], [1.0, 1.0], [1.0, -1.0]], dtype=like.dtype,
                                          device=like.device)
    return _CORNER_SIGNS[key]


def _features_torch(object_box: torch.Tensor, obstacle_boxes: torch.Tensor, velocity: torch.Tensor,
                    angle: str, max_distance: float | None = None) -> torch.Tensor:
    # The ops of bbhgg.geometry (box_distance, corner_distances, bearing), fused into a few tensor ops (the
    # tests check it against the geometry helpers). Used off the CPU or with autograd; see _features.
    pos, half = obstacle_boxes.split(2, dim=-1)                           # [*B, k, 2] each
    centre, puck_half = object_box.unsqueeze(-2).split(2, dim=-1)         # [*B, 1, 2] each
    rel = pos - centre                                                    # puck centre -> obstacle centre
    gap = (rel.abs() - (half + puck_half)).clamp_min(0.0)                 # box_gap
    corners = rel.unsqueeze(-2) + _corner_signs(rel) * half.unsqueeze(-2)  # [*B, k, 4, 2] puck -> corners
    v = torch.cat([gap.unsqueeze(-2), corners], dim=-2)                   # [*B, k, 5, 2]
    dists = torch.hypot(*v.unbind(-1))                                    # [*B, k, 5]: d_i, then the corners
    if max_distance is not None:
        dists = dists.clamp_max(max_distance)
    dx, dy = rel.unbind(-1)
    a = torch.atan2(dy, dx)                                               # [*B, k]
    if angle == "sincos":
        ang = torch.stack([a.sin(), a.cos()], dim=-1)
    else:
        deg = torch.rad2deg(a).remainder(360.0)
        ang = torch.where(deg >= 360.0, deg - 360.0, deg)[..., None]  # -tiny rounds to 360.0 in float
    return torch.cat([pos, velocity, dists, ang], dim=-1).flatten(-2)


_CORNER_SIGNS_NP = np.array([[-1.0, 1.0], [-1.0, -1.0], [1.0, 1.0], [1.0, -1.0]])


def _features_numpy(object_box: torch.Tensor, obstacle_boxes: torch.Tensor, velocity: torch.Tensor,
                    angle: str, max_distance: float | None = None) -> torch.Tensor:
    # The same ops as _features_torch on numpy views of the (CPU) tensors: on the env's small per-step
    # arrays ([32, k, 4]) numpy's per-op cost is a fraction of torch's, and this runs on every env step.
    o, b, v = object_box.numpy(), obstacle_boxes.numpy(), velocity.numpy()
    pos, half = b[..., :2], b[..., 2:4]
    rel = pos - o[..., None, :2]
    gap = np.maximum(np.abs(rel) - (half + o[..., None, 2:4]), 0.0)
    corners = rel[..., None, :] + _CORNER_SIGNS_NP.astype(rel.dtype) * half[..., None, :]
    vecs = np.concatenate([gap[..., None, :], corners], axis=-2)
    dists = np.hypot(vecs[..., 0], vecs[..., 1])
    if max_distance is not None:
        dists = np.minimum(dists, np.asarray(max_distance, dtype=dists.dtype))
    a = np.arctan2(rel[..., 1], rel[..., 0])
    if angle == "sincos":
        ang = np.stack([np.sin(a), np.cos(a)], axis=-1)
    else:
        deg = np.remainder(np.rad2deg(a), 360.0).astype(a.dtype)
        ang = np.where(deg >= 360.0, deg - 360.0, deg)[..., None]
    out = np.concatenate([pos, v.astype(pos.dtype, copy=False), dists, ang], axis=-1)
    return torch.from_numpy(np.ascontiguousarray(out.reshape(*out.shape[:-2], -1)))


def _features(object_box: torch.Tensor, obstacle_boxes: torch.Tensor, velocity: torch.Tensor,
              angle: str, max_distance: float | None = None) -> torch.Tensor:
    """eq. 13's features: the numpy path for plain CPU tensors (the env's), else the torch ops."""
    tensors = (object_box, obstacle_boxes, velocity)
    if all(t.device.type == "cpu" and not t.requires_grad and t.dtype in (torch.float32, torch.float64)
           for t in tensors) and len({t.dtype for t in tensors}) == 1:
        return _features_numpy(object_box, obstacle_boxes, velocity, angle, max_distance)
    return _features_torch(object_box, obstacle_boxes, velocity, angle, max_distance)


def obstacle_features(object_box: torch.Tensor, obstacle_boxes: torch.Tensor,
                      prev_obstacle_boxes: torch.Tensor | None = None, dt: float | None = None, *,
                      angle: str = "sincos", max_distance: float | None = None) -> torch.Tensor:
    """The stateless state extension: ``[*B, n_obstacles * F]`` features of boxes with any batch shape ``B``.

    The velocity is ``(obstacle_boxes - prev_obstacle_boxes)[..., :2] / dt``; without ``prev_obstacle_boxes``
    it is 0 (the convention of the first observation after a reset).

    Args:
        object_box: ``[*B, 4]`` puck box ``(x, y, hx, hy)``.
        obstacle_boxes: ``[*B, n_obstacles, 4]``.
        prev_obstacle_boxes: ``[*B, n_obstacles, 4]`` the boxes one control step earlier, or None.
        dt: the control time step in seconds; required with ``prev_obstacle_boxes``.

    Keyword Args:
        angle (str): ``"sincos"`` (11 numbers per obstacle) or ``"degrees"`` (10). Defaults to ``"sincos"``.
        max_distance (float, optional): cap of the five distances (``min_dist``, ``corner_dist``), in the boxes'
            units; None (the default, as the paper) leaves them as they are.

    Raises:
        ValueError: bad ``angle`` or ``max_distance``, a missing or non-positive ``dt`` with
            ``prev_obstacle_boxes``, or shapes that do not match.

    Examples:
        >>> puck = torch.tensor([0.0, 0.0, 0.1, 0.1])
        >>> bar = torch.tensor([[1.0, 0.0, 0.2, 0.1]])
        >>> f = obstacle_features(puck, bar, bar - torch.tensor([0.25, 0.0, 0.0, 0.0]), dt=0.25)
        >>> f[OBSTACLE_FEATURE_LAYOUT[1][1]], f[4]   # velocity (1 m/s along x) and the gap 1 - 0.1 - 0.2
        (tensor([1., 0.]), tensor(0.7000))
        >>> obstacle_features(puck, torch.zeros(0, 4)).shape   # no obstacle: an empty feature
        torch.Size([0])
        >>> unseen = torch.tensor([100.0, 100.0, 0.0, 0.0])     # SlotsToBoxes' puck that is not visible
        >>> obstacle_features(unseen, bar)[4:9].round(), obstacle_features(unseen, bar, max_distance=1.0)[4:9]
        (tensor([141., 141., 141., 141., 141.]), tensor([1., 1., 1., 1., 1.]))
    """
    feature_size(angle)  # validates ``angle``
    max_distance = _check_max_distance(max_distance)
    if object_box.shape[-1] != 4 or obstacle_boxes.shape[-1] != 4 or obstacle_boxes.dim() < 2 \
            or obstacle_boxes.shape[:-2] != object_box.shape[:-1]:
        raise ValueError(f"expected object_box [*B, 4] and obstacle_boxes [*B, k, 4], got "
                         f"{tuple(object_box.shape)} and {tuple(obstacle_boxes.shape)}")
    pos = obstacle_boxes[..., :2]
    if prev_obstacle_boxes is None:
        velocity = torch.zeros_like(pos)
    else:
        if prev_obstacle_boxes.shape != obstacle_boxes.shape:
            raise ValueError(f"prev_obstacle_boxes {tuple(prev_obstacle_boxes.shape)} does not match "
                             f"obstacle_boxes {tuple(obstacle_boxes.shape)}")
        velocity = (pos - prev_obstacle_boxes[..., :2]) / _check_dt(dt)
    return _features(object_box, obstacle_boxes, velocity, angle, max_distance)


def _check_max_distance(max_distance: float | None) -> float | None:
    if max_distance is None:
        return None
    max_distance = float(max_distance)
    if not (math.isfinite(max_distance) and max_distance > 0):
        raise ValueError(f"max_distance must be a positive finite distance or None, got {max_distance}")
    return max_distance


def _check_dt(dt: float | None) -> float:
    if dt is None:
        raise ValueError("dt is needed for the velocity: pass it, or attach the transform to an env with control_dt")
    dt = float(dt)
    if not (math.isfinite(dt) and dt > 0):
        raise ValueError(f"dt must be a positive finite number of seconds, got {dt}")
    return dt


class ObstacleStateExtension(Transform):
    """Writes ``obstacle_features`` (eq. 13) from ``object_box`` and ``obstacle_boxes``.

    Per obstacle: its centre, its velocity (finite difference of the centre over the control ``dt``), the
    minimal box-to-box distance to the puck ``d_i``, the distances from the puck centre to the obstacle's
    four corners and the angle from the puck to the obstacle; see :data:`OBSTACLE_FEATURE_LAYOUT`. A task
    without obstacles (FetchPush) gets a ``[0]``-wide feature.

    **On an env** (:class:`~torchrl.envs.TransformedEnv`) the transform is stateful: it keeps the obstacle
    centres of the latest observation and the latest velocity per env (non-persistent buffers of the env's
    batch shape, sized at the first reset). A reset, full or partial through ``"_reset"``, zeroes the
    velocity of the reset envs only; their next step's velocity is measured from the reset positions. The
    other envs keep their state (TorchRL's ``EnvBase.reset`` returns zeros in the rows it did not reset; a
    rollout or collector keeps those rows' latest step). ``dt`` defaults to the base env's ``control_dt``,
    looked up at the first step (and again after :meth:`clone`).

    **On a tensordict** (``forward``: a replay-buffer transform, or ``t(td)`` offline, any batch shape) it
    is stateless and reads only the tensordict:

    * ``("next", "obstacle_features")`` from the ``"next"`` boxes, with the root ``obstacle_boxes`` as the
      previous boxes: exact, since a transition never spans a reset;
    * the root ``obstacle_features`` from the root boxes, with the velocity from ``prev_key`` (the boxes one
      step earlier) when the tensordict carries it, else 0.

    .. warning:: A stored transition does not hold the boxes before its root observation, so a replay
        buffer that recomputes root features without ``prev_key`` zeroes the root velocity. Data collected
        through the env path already hold exact features at both levels: recompute only what changed (e.g.
        after editing boxes), or use :func:`obstacle_features` directly.

    Args:
        dt (float, optional): control time step in seconds. Defaults to the parent env's ``control_dt``.

    Keyword Args:
        angle (str): ``"sincos"`` (11 numbers per obstacle) or ``"degrees"`` (the paper's raw angle mod 360,
            10 numbers). Defaults to ``"sincos"``.
        max_distance (float, optional): cap of the five distances per obstacle, in the boxes' units (not in the
            paper): an unseen puck (``NOT_VISIBLE_BOX``) then reads as this far from everything instead of
            ~140 m, which keeps the running normaliser's std on the table's scale. None (the default) leaves
            the distances as they are.
        in_keys (list of NestedKey): the puck box and obstacle boxes keys. Defaults to
            ``["object_box", "obstacle_boxes"]``.
        out_keys (list of NestedKey): the feature key. Defaults to ``["obstacle_features"]``.
        prev_key (NestedKey): where ``forward`` looks for the boxes one step before the root observation.
            Defaults to ``"prev_obstacle_boxes"``.

    Examples:
        >>> from torchrl.envs import TransformedEnv
        >>> from bbhgg.envs import make_env
        >>> env = TransformedEnv(make_env("FetchMovingObstacle", 2, seed=0), ObstacleStateExtension())
        >>> td = env.reset()
        >>> td["obstacle_features"].shape
        torch.Size([2, 11])
        >>> bool((td["obstacle_features"][:, 2:4] == 0).all())   # no velocity at the first observation
        True
        >>> td = env.rand_step(td)
        >>> bool((td["next", "obstacle_features"][:, 2] != 0).all())   # the bar moves along x
        True
    """

    def __init__(self, dt: float | None = None, *, angle: str = "sincos", max_distance: float | None = None,
                 in_keys: list[NestedKey] | None = None, out_keys: list[NestedKey] | None = None,
                 prev_key: NestedKey = "prev_obstacle_boxes") -> None:
        in_keys = ["object_box", "obstacle_boxes"] if in_keys is None else list(in_keys)
        out_keys = ["obstacle_features"] if out_keys is None else list(out_keys)
        if len(in_keys) != 2 or len(out_keys) != 1:
            raise ValueError(f"in_keys must be [object_box, obstacle_boxes] and out_keys one key, got {in_keys}, "
                             f"{out_keys}")
        super().__init__(in_keys=in_keys, out_keys=out_keys)
        self.angle = angle
        self.feature_size = feature_size(angle)
        self.dt = None if dt is None else _check_dt(dt)
        self.max_distance = _check_max_distance(max_distance)
        self.prev_key = prev_key
        self._env_dt_cache: float | None = None
        self.register_buffer("_prev_pos", None, persistent=False)
        self.register_buffer("_vel", None, persistent=False)

    # ---------------------------------------------------------------------------------------------- helpers
    def _env_dt(self) -> float:
        if self.dt is not None:
            return self.dt
        if self._env_dt_cache is None:
            try:
                parent = self.parent
            except AttributeError:
                parent = None
            base = getattr(parent, "base_env", parent)
            self._env_dt_cache = _check_dt(getattr(base, "control_dt", None))
        return self._env_dt_cache

    def clone(self) -> ObstacleStateExtension:
        out = super().clone()
        out._env_dt_cache = None  # the clone may go on another env
        return out

    def _set_state(self, prev: torch.Tensor, vel: torch.Tensor) -> None:
        # Re-assigned, never updated in place (``clone()`` shares buffers); written straight into ``_buffers``,
        # which is what ``nn.Module.__setattr__`` does for a registered buffer, at a fraction of its cost.
        self._buffers["_prev_pos"], self._buffers["_vel"] = prev, vel

    def _write(self, td: TensorDictBase, velocity: torch.Tensor) -> TensorDictBase:
        obj_key, boxes_key = self.in_keys
        td.set(self.out_keys[0], _features(td[obj_key], td[boxes_key], velocity, self.angle, self.max_distance))
        return td

    # ------------------------------------------------------------------------------------- env (stateful)
    def _reset(self, tensordict: TensorDictBase | None, tensordict_reset: TensorDictBase) -> TensorDictBase:
        pos = tensordict_reset[self.in_keys[1]][..., :2]
        mask = None if tensordict is None else tensordict.get("_reset", None)
        if mask is None or self._prev_pos is None or self._prev_pos.shape != pos.shape:
            prev, vel = pos.clone(), torch.zeros_like(pos)
        else:
            m = mask.reshape(tensordict_reset.batch_size)[..., None, None]
            prev = torch.where(m, pos, self._prev_pos)
            vel = torch.where(m, torch.zeros_like(pos), self._vel)
        self._set_state(prev, vel)
        return self._write(tensordict_reset, vel)

    def _call(self, next_tensordict: TensorDictBase) -> TensorDictBase:
        pos = next_tensordict[self.in_keys[1]][..., :2]
        if self._prev_pos is None or self._prev_pos.shape != pos.shape:  # stepped before any reset through us
            vel = torch.zeros_like(pos)
        else:
            vel = (pos - self._prev_pos) / self._env_dt()
        self._set_state(pos.clone(), vel)
        return self._write(next_tensordict, vel)

    # ------------------------------------------------------------------------------- tensordict (stateless)
    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        obj_key, boxes_key = self.in_keys
        out_key = self.out_keys[0]
        nxt = ("next", boxes_key) if isinstance(boxes_key, str) else ("next", *boxes_key)
        keys = tensordict.keys(True)
        root_boxes = tensordict.get(boxes_key, None)
        has_root = root_boxes is not None and obj_key in keys
        has_next = nxt in keys
        if not (has_root or has_next):
            raise KeyError(f"{type(self).__name__}: {self.in_keys} found neither at the root nor under 'next'")
        if has_next:
            n = tensordict["next"]
            n.set(out_key, obstacle_features(n[obj_key], n[boxes_key], root_boxes, self._dt_if(root_boxes),
                                             angle=self.angle, max_distance=self.max_distance))
        if has_root:
            prev = tensordict.get(self.prev_key, None)
            tensordict.set(out_key, obstacle_features(tensordict[obj_key], tensordict[boxes_key], prev,
                                                      self._dt_if(prev), angle=self.angle,
                                                      max_distance=self.max_distance))
        return tensordict

    def _dt_if(self, prev: torch.Tensor | None) -> float | None:
        return None if prev is None else self._env_dt()

    # ------------------------------------------------------------------------------------------------ specs
    def transform_observation_spec(self, observation_spec: TensorSpec) -> TensorSpec:
        boxes = observation_spec[self.in_keys[1]]
        shape = (*boxes.shape[:-2], boxes.shape[-2] * self.feature_size)
        spec = Unbounded(shape, dtype=boxes.dtype, device=boxes.device)
        if isinstance(observation_spec, Composite):
            observation_spec[self.out_keys[0]] = spec
            return observation_spec
        return spec

    def __repr__(self) -> str:
        return f"{type(self).__name__}(dt={self.dt}, angle={self.angle!r}, max_distance={self.max_distance}, " \
               f"in_keys={self.in_keys}, out_keys={self.out_keys})"
