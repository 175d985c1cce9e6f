"""Perception transforms (paper Sec. V-B, V-C1): ``pixels`` -> per-slot boxes -> ``object_box``/``obstacle_boxes`` in metres.

* :class:`BboxEncoderTransform` runs a trained :class:`~bbhgg.perception.BboxEncoder` on the env's ``pixels``
  (one batched forward for all envs, no gradient) and writes ``slot_boxes`` ``[..., K, 4]`` (``(cx, cy, hx,
  hy)``, normalised image units, x right, y down) and ``slot_presence`` ``[..., K]``.
* :class:`SlotsToBoxes` picks the slots that index inference (Algorithm 1, :mod:`bbhgg.pipeline.index_inference`)
  found for the puck and the obstacles and maps them to table metres through the task's
  :class:`~bbhgg.envs.TopDownCamera`, writing the same keys as the simulator (overwriting them), plus
  ``collision`` from the encoder's boxes, so :class:`~bbhgg.transforms.ObstacleStateExtension` and
  :class:`~bbhgg.transforms.CollisionPenaltyReward` downstream cannot tell the difference.

A typical Bbox-HGG stack::

    TransformedEnv(make_env(task, n, from_pixels=True),
                   Compose(BboxEncoderTransform(".cache/perception/bbox/bbox_encoder.pt"),
                           SlotsToBoxes.from_index_file(".cache/perception/index/<task>.json"),
                           ObstacleStateExtension(), CollisionPenaltyReward(eta=-3.0)))
"""
from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import torch
from tensordict import TensorDictBase
from tensordict.utils import NestedKey
from torchrl.data import Bounded, Categorical, Composite, TensorSpec, Unbounded
from torchrl.envs import Transform

from bbhgg.envs.camera import TopDownCamera
from bbhgg.geometry import boxes_overlap
from bbhgg.perception.bbox_encoder import BboxEncoder, load_bbox_encoder, pixels_to_input
from bbhgg.perception.duplicates import suppress_duplicates

__all__ = ["BboxEncoderTransform", "SlotsToBoxes", "NOT_VISIBLE_BOX"]

#: ``object_box`` written when the puck's slot is not present (presence <= threshold): far away, size 0, as the
#: authors' ``(100, 100, 0, 0)`` (reference ``original-envs-perception.md`` §4.1), here in metres.
NOT_VISIBLE_BOX = (100.0, 100.0, 0.0, 0.0)


def _call_root_and_next(transform: Transform, tensordict: TensorDictBase, fn=None) -> TensorDictBase:
    """A stateless transform's ``forward`` on any tensordict: ``_call`` (or ``fn``) on the root and on ``"next"``,
    where the first in-key is."""
    fn = transform._call if fn is None else fn
    key = transform.in_keys[0]
    nxt = ("next", key) if isinstance(key, str) else ("next", *key)
    keys = tensordict.keys(True)
    if key not in keys and nxt not in keys:
        raise KeyError(f"{type(transform).__name__}: {key!r} found neither at the root nor under 'next'")
    if key in keys:
        fn(tensordict)
    if nxt in keys:
        fn(tensordict["next"])
    return tensordict


class BboxEncoderTransform(Transform):
    """Encodes ``pixels`` (uint8 ``[..., H, W, 3]``) into per-slot boxes and presence with a BboxEncoder.

    Works on reset and step (env path), and on any tensordict through ``forward`` (root and ``"next"``, e.g.
    as a replay-buffer transform). The encoder runs in eval mode under ``torch.no_grad``, once per call over
    all envs of the batch. ``pixels`` stay in the tensordict.

    Args:
        encoder: a :class:`~bbhgg.perception.BboxEncoder`, or the path of a ``bbox_encoder.pt`` written by
            ``recipes/train_bbox_encoder.py``.

    Keyword Args:
        in_keys (list of NestedKey): the pixels key. Defaults to ``["pixels"]``.
        out_keys (list of NestedKey): boxes and presence keys. Defaults to ``["slot_boxes", "slot_presence"]``.
        suppress_iou (float, optional): switch off duplicate slots: of present slots (presence > 0.8) whose boxes
            overlap by more than this IoU only the most present keeps its presence
            (:func:`~bbhgg.perception.duplicates.suppress_duplicates`). Defaults to ``None`` (off: every slot as
            the encoder gives it).
        device (torch.device or str, optional): where the encoder runs (e.g. ``"cuda"``): the uint8 pixels are
            moved there, cast and encoded there, and the boxes and presence come back on the pixels' device, so
            the env and its outputs stay on the CPU. Moving the transform (``TransformedEnv`` moves its
            transforms to the env's device) leaves the encoder on this device. Defaults to ``None``: the
            encoder stays where it is, and moves with the transform.

    Raises:
        FileNotFoundError / ValueError: a missing or unreadable checkpoint.
        ValueError: (when called) pixels that are not uint8 ``[..., S, S, 3]`` with the encoder's size ``S``.

    Examples:
        >>> from torchrl.envs import TransformedEnv
        >>> from bbhgg.envs import make_env
        >>> from bbhgg.perception import BboxEncoder
        >>> env = TransformedEnv(make_env("FetchMovingObstacle", 2, from_pixels=True, seed=0),
        ...                      BboxEncoderTransform(BboxEncoder()))
        >>> td = env.reset()
        >>> td["slot_boxes"].shape, td["slot_presence"].shape
        (torch.Size([2, 5, 4]), torch.Size([2, 5]))
    """

    def __init__(self, encoder: BboxEncoder | str | Path, *, in_keys: Sequence[NestedKey] | None = None,
                 out_keys: Sequence[NestedKey] | None = None, suppress_iou: float | None = None,
                 device: torch.device | str | None = None) -> None:
        in_keys = ["pixels"] if in_keys is None else list(in_keys)
        out_keys = ["slot_boxes", "slot_presence"] if out_keys is None else list(out_keys)
        if len(in_keys) != 1 or len(out_keys) != 2:
            raise ValueError(f"in_keys must be one pixels key and out_keys [boxes, presence], got {in_keys}, {out_keys}")
        super().__init__(in_keys=in_keys, out_keys=out_keys)
        if not isinstance(encoder, BboxEncoder):
            encoder = load_bbox_encoder(encoder)
        if suppress_iou is not None and not 0.0 <= suppress_iou < 1.0:
            raise ValueError(f"suppress_iou must be in [0, 1) or None, got {suppress_iou}")
        self.suppress_iou = suppress_iou
        self.encoder = encoder.eval()
        for p in self.encoder.parameters():
            p.requires_grad_(False)
        self.encoder_device = None if device is None else torch.device(device)
        if self.encoder_device is not None:
            self.encoder.to(self.encoder_device)

    def to(self, *args, **kwargs) -> BboxEncoderTransform:
        """Moves the transform; an encoder given a ``device`` stays there."""
        out = super().to(*args, **kwargs)
        if self.encoder_device is not None:
            self.encoder.to(self.encoder_device)
        return out

    @property
    def slots(self) -> int:
        return self.encoder.cfg.slots

    def encode(self, pixels: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Boxes ``[..., K, 4]`` and presence ``[..., K]`` of uint8 pixels ``[..., H, W, 3]``."""
        self.encoder.eval()
        with torch.no_grad():
            dev = next(self.encoder.parameters()).device
            # uint8 to the encoder's device (a quarter of float32's bytes), cast there
            x = pixels_to_input(pixels.to(dev, non_blocking=True), self.encoder.cfg.image_size)
            boxes, pres = self.encoder.encode(x)
            if self.suppress_iou is not None:
                pres = suppress_duplicates(boxes, pres, iou_threshold=self.suppress_iou)
        lead = pixels.shape[:-3]
        return (boxes.to(pixels.device).reshape(*lead, self.slots, 4),
                pres.to(pixels.device).reshape(*lead, self.slots))

    def _call(self, next_tensordict: TensorDictBase) -> TensorDictBase:
        boxes, pres = self.encode(next_tensordict[self.in_keys[0]])
        next_tensordict.set(self.out_keys[0], boxes)
        next_tensordict.set(self.out_keys[1], pres)
        return next_tensordict

    def _reset(self, tensordict: TensorDictBase | None, tensordict_reset: TensorDictBase) -> TensorDictBase:
        return self._call(tensordict_reset)

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        return _call_root_and_next(self, tensordict)

    def transform_observation_spec(self, observation_spec: TensorSpec) -> TensorSpec:
        pix = observation_spec[self.in_keys[0]]
        s = self.encoder.cfg.image_size
        if pix.dtype != torch.uint8 or len(pix.shape) < 3 or tuple(pix.shape[-3:]) != (s, s, 3):
            raise ValueError(f"{type(self).__name__}: the env's {self.in_keys[0]!r} are {pix.dtype} "
                             f"{tuple(pix.shape)}; the encoder needs uint8 [..., {s}, {s}, 3]")
        lead = tuple(pix.shape[:-3])
        observation_spec[self.out_keys[0]] = Unbounded((*lead, self.slots, 4), dtype=torch.float32, device=pix.device)
        observation_spec[self.out_keys[1]] = Bounded(0.0, 1.0, (*lead, self.slots), dtype=torch.float32,
                                                     device=pix.device)
        return observation_spec

    def __repr__(self) -> str:
        dev = "" if self.encoder_device is None else f", device={self.encoder_device}"
        return f"{type(self).__name__}(slots={self.slots}, in_keys={self.in_keys}, out_keys={self.out_keys}{dev})"


class SlotsToBoxes(Transform):
    """Maps the puck's and the obstacles' slots to ``object_box`` and ``obstacle_boxes`` in table metres.

    ``object_box`` is slot ``object_slot``'s box, or :data:`NOT_VISIBLE_BOX` where its presence is at most
    ``threshold`` (0.8, paper Algorithm 1); ``obstacle_boxes`` are the boxes of ``obstacle_slots`` in that order, with no
    presence check (as the authors). A slot argument may be a group of slots (index inference's
    ``object_slots``/``obstacle_groups``: one object MONet split over several slots); the group's box is the union
    of its present slots' boxes (of all its slots where none is present), and the puck is visible if any of its
    slots is present. Normalised image units become metres through the camera on the plane
    ``plane_z`` (default: the camera's own, the table top). Existing keys (the simulator's boxes and
    ``collision``) are overwritten, so the agent sees the encoder's boxes; ``collision`` becomes the 2-D overlap
    of the encoder's puck box with any obstacle box (touching counts; never when the puck is not visible).

    With ``hold_unseen=True`` (not in the paper; off by default) the puck keeps, while the encoder does not see
    it, the box it had when last seen in the episode, and ``collision`` is computed with that box: in a tall
    obstacle's shadow (FetchSlideObstacle's 20 cm bar hides a puck pressed against it) the puck is hidden
    exactly when it touches the obstacle, and without the hold the penalty misses those contacts
    (``benchmarks/collision_agreement.py``). The held box is per env, set at every reset; the stateless
    ``forward`` (a tensordict without an env, e.g. from a replay buffer) does not hold.

    With ``obstacle_tops`` (and ``object_top``; not in the paper; off by default) a box is the footprint of an
    upright object of that height whose silhouette the encoder found
    (:meth:`~bbhgg.envs.TopDownCamera.silhouette_box_to_world`): the top camera sees a tall obstacle's top face
    spread away from the image centre (FetchSlideObstacle's 20 cm bar by up to ~2.5 cm), and on the table plane
    its box overlaps a puck that passes beside it.

    With ``keep_object_box=True`` (not in the paper; off by default) only the obstacles come from the image: the
    env's ``object_box`` (the puck's simulated centre, which the agent's observation holds anyway, and its known
    half size) is left as it is, the puck counts as always seen, and ``collision`` is that box against the
    encoder's obstacle boxes. The paper takes the puck's box from the image too, and loses it wherever the puck is
    hidden or leaves the picture (``benchmarks/state_agreement.py``: 12-49 % of a scripted pusher's frames).

    Args:
        object_slot: the puck's slot, or its group of slots (index inference's ``object_slots``).
        obstacle_slots: the obstacles' slots (or groups of slots), in the order the boxes are written.
        camera: the scene's camera; defaults to the parent env's ``camera`` (looked up at the first call).

    Keyword Args:
        threshold (float): presence threshold of the puck. Defaults to 0.8.
        plane_z (float, optional): height of the plane the boxes are mapped onto. Defaults to the camera's.
        collision_key (NestedKey, optional): where the encoder-box collision is written; None keeps the env's.
            Defaults to ``"collision"``.
        hold_unseen (bool): hold the puck's last seen box while it is unseen (env steps only). Defaults to False.
        keep_object_box (bool): keep the tensordict's ``object_box`` (the env's) and map only the obstacles' slots.
            Defaults to False.
        object_top (float): the puck's height above the plane, metres (with ``obstacle_tops``). Defaults to 0.
        obstacle_tops (sequence of float, optional): each obstacle's height above the plane, metres, in the
            order of ``obstacle_slots``; None (the default) maps every box on the plane.
        in_keys (list of NestedKey): defaults to ``["slot_boxes", "slot_presence"]``.
        out_keys (list of NestedKey): defaults to ``["object_box", "obstacle_boxes"]``.

    Examples:
        >>> from tensordict import TensorDict
        >>> cam = TopDownCamera(pos=(1.3, 0.75, 2.5), fovy=15.0, width=64, height=64, plane_z=0.4)
        >>> t = SlotsToBoxes(object_slot=2, obstacle_slots=[0], camera=cam)
        >>> boxes = torch.zeros(1, 5, 4); boxes[0, 2] = torch.tensor([0.0, 0.0, 0.1, 0.1])
        >>> td = t(TensorDict({"slot_boxes": boxes, "slot_presence": torch.ones(1, 5)}, [1]))
        >>> td["object_box"].round(decimals=3), td["obstacle_boxes"].shape
        (tensor([[1.3000, 0.7500, 0.0270, 0.0270]]), torch.Size([1, 1, 4]))
        >>> td = t(TensorDict({"slot_boxes": boxes, "slot_presence": torch.zeros(1, 5)}, [1]))
        >>> td["object_box"]   # not visible
        tensor([[100., 100.,   0.,   0.]])
    """

    def __init__(self, object_slot: int, obstacle_slots: Sequence[int], camera: TopDownCamera | None = None, *,
                 threshold: float = 0.8, plane_z: float | None = None, collision_key: NestedKey | None = "collision",
                 hold_unseen: bool = False, keep_object_box: bool = False, object_top: float = 0.0,
                 obstacle_tops: Sequence[float] | None = None, in_keys: Sequence[NestedKey] | None = None,
                 out_keys: Sequence[NestedKey] | None = None) -> None:
        in_keys = ["slot_boxes", "slot_presence"] if in_keys is None else list(in_keys)
        out_keys = ["object_box", "obstacle_boxes"] if out_keys is None else list(out_keys)
        if len(in_keys) != 2 or len(out_keys) != 2:
            raise ValueError(f"in_keys must be [boxes, presence] and out_keys [object_box, obstacle_boxes], got "
                             f"{in_keys}, {out_keys}")
        super().__init__(in_keys=in_keys, out_keys=out_keys)
        as_group = lambda g: [int(g)] if isinstance(g, (int, np.integer)) else [int(x) for x in g]  # noqa: E731
        self.object_slots = as_group(object_slot)
        self.obstacle_groups = [as_group(g) for g in obstacle_slots]
        slots = self.object_slots + [x for g in self.obstacle_groups for x in g]
        if not self.object_slots or any(not g for g in self.obstacle_groups) or any(x < 0 for x in slots) \
                or len(set(slots)) != len(slots):
            raise ValueError(f"slots must be distinct non-negative indices, got object {object_slot}, obstacles "
                             f"{list(obstacle_slots)}")
        self.object_slot = self.object_slots[0]
        self.obstacle_slots = [g[0] for g in self.obstacle_groups]
        self.threshold = float(threshold)
        self.plane_z = plane_z
        self.collision_key = collision_key
        self.hold_unseen = bool(hold_unseen)
        self.keep_object_box = bool(keep_object_box)
        if self.keep_object_box and self.hold_unseen:
            raise ValueError("hold_unseen holds the encoder's puck box, and keep_object_box does not use it")
        if obstacle_tops is not None and len(obstacle_tops) != len(self.obstacle_groups):
            raise ValueError(f"obstacle_tops needs one height per obstacle ({len(self.obstacle_groups)}), got "
                             f"{list(obstacle_tops)}")
        if object_top and obstacle_tops is None:
            raise ValueError("object_top is used with obstacle_tops: give the obstacles' heights too")
        self.object_top = float(object_top)
        self.obstacle_tops = None if obstacle_tops is None else [float(h) for h in obstacle_tops]
        self._tops = torch.zeros(max(slots) + 1, dtype=torch.float64)    # per slot, built once
        self._tops[self.object_slots] = self.object_top
        for g, h in zip(self.obstacle_groups, self.obstacle_tops or []):
            self._tops[g] = h
        self._held: tuple[torch.Tensor, torch.Tensor] | None = None   # (last seen puck box, seen yet) per env
        self._camera = camera

    @classmethod
    def from_index_file(cls, path: str | Path, camera: TopDownCamera | None = None, **kwargs) -> SlotsToBoxes:
        """Build from the JSON written by ``recipes/index_inference.py`` (``object_slot``, ``obstacle_slots``).

        Args:
            path: the JSON file.
            camera: the scene's camera; defaults to the parent env's.
            **kwargs: other keyword arguments of :class:`SlotsToBoxes`.

        Raises:
            FileNotFoundError: no such file.
            ValueError: a file without the two fields.
        """
        path = Path(path)
        if not path.is_file():
            raise FileNotFoundError(f"no index-inference result at {path}; run recipes/index_inference.py")
        try:
            d = json.loads(path.read_text())
            return cls(d.get("object_slots", d["object_slot"]), d.get("obstacle_groups", d["obstacle_slots"]), camera,
                       **kwargs)
        except (json.JSONDecodeError, KeyError, TypeError) as e:
            raise ValueError(f"{path} is not an index-inference result: {type(e).__name__}: {e}") from None

    @property
    def camera(self) -> TopDownCamera:
        if self._camera is None:
            try:
                parent = self.parent
            except AttributeError:
                parent = None
            base = getattr(parent, "base_env", parent)
            cam = getattr(base, "camera", None)
            if not isinstance(cam, TopDownCamera):
                raise RuntimeError(f"{type(self).__name__} needs a camera: pass camera=..., or attach it to an env "
                                   "whose base env has a TopDownCamera `camera`")
            self._camera = cam
        return self._camera

    def to_metres(self, slot_boxes: torch.Tensor, slot_presence: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """``(object_box [..., 4], obstacle_boxes [..., k, 4])`` in metres from per-slot boxes and presence."""
        k = slot_boxes.shape[-2]
        if slot_boxes.shape[-1] != 4 or slot_presence.shape != slot_boxes.shape[:-1]:
            raise ValueError(f"expected slot boxes [..., K, 4] and presence [..., K], got {tuple(slot_boxes.shape)} "
                             f"and {tuple(slot_presence.shape)}")
        if max(self.object_slots + [x for g in self.obstacle_groups for x in g]) >= k:
            raise ValueError(f"slot indices {self.object_slots}, {self.obstacle_groups} out of range for {k} slots")
        if self.obstacle_tops is None:
            metres = self.camera.normalized_box_to_world(slot_boxes, self.plane_z)
        else:
            m = self._tops.numel()             # the slots up to the last one used: the others are never read
            metres = self.camera.silhouette_box_to_world(slot_boxes[..., :m, :], self._tops.to(slot_boxes),
                                                         self.plane_z)
        obj, visible = self._union(metres, slot_presence, self.object_slots)
        far = torch.tensor(NOT_VISIBLE_BOX, dtype=obj.dtype, device=obj.device)
        obj = torch.where(visible[..., None], obj, far)
        if self.obstacle_groups:
            obstacles = torch.stack([self._union(metres, slot_presence, g)[0] for g in self.obstacle_groups], -2)
        else:
            obstacles = metres[..., :0, :]
        return obj, obstacles

    def _union(self, boxes: torch.Tensor, presence: torch.Tensor, group: list[int]) -> tuple[torch.Tensor, torch.Tensor]:
        """Union box of a group's present slots (of all its slots where none is present); is any slot present."""
        b, p = boxes[..., group, :], presence[..., group] > self.threshold
        if len(group) == 1:
            return b[..., 0, :], p[..., 0]
        use = torch.where(p.any(-1, keepdim=True), p, torch.ones_like(p))[..., None]
        inf = torch.tensor(float("inf"), dtype=b.dtype, device=b.device)
        lo = torch.where(use, b[..., :2] - b[..., 2:], inf).amin(-2)
        hi = torch.where(use, b[..., :2] + b[..., 2:], -inf).amax(-2)
        return torch.cat([(lo + hi) / 2, (hi - lo) / 2], -1), p.any(-1)

    def _boxes(self, td: TensorDictBase) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        obj, obstacles = self.to_metres(td[self.in_keys[0]], td[self.in_keys[1]])
        if self.keep_object_box:
            kept = td.get(self.out_keys[0], None)
            if kept is None:
                raise KeyError(f"keep_object_box=True keeps {self.out_keys[0]!r}, but the tensordict has none")
            return kept.to(obstacles.dtype), obstacles, torch.ones(kept.shape[:-1], dtype=torch.bool,
                                                                     device=kept.device)
        visible = (td[self.in_keys[1]][..., self.object_slots] > self.threshold).any(-1)
        return obj, obstacles, visible

    def _write(self, td: TensorDictBase, obj: torch.Tensor, obstacles: torch.Tensor,
               visible: torch.Tensor) -> TensorDictBase:
        td.set(self.out_keys[0], obj)
        td.set(self.out_keys[1], obstacles)
        if self.collision_key is not None:
            if obstacles.shape[-2]:
                hit = boxes_overlap(obj.unsqueeze(-2), obstacles).any(-1)
            else:
                hit = torch.zeros_like(visible)
            td.set(self.collision_key, (hit & visible).unsqueeze(-1))
        return td

    def _stateless(self, td: TensorDictBase) -> TensorDictBase:
        return self._write(td, *self._boxes(td))

    def _hold(self, obj: torch.Tensor, visible: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """This step's puck box and visibility with the last seen box held where it is unseen; updates the hold."""
        if self._held is not None and self._held[0].shape == obj.shape:
            last, seen = self._held
            obj, visible = torch.where(visible[..., None], obj, last), visible | seen
        self._held = (obj, visible)
        return obj, visible

    # ------------------------------------------------------------------------------------- env (stateful)
    def _call(self, next_tensordict: TensorDictBase) -> TensorDictBase:
        obj, obstacles, visible = self._boxes(next_tensordict)
        if self.hold_unseen:
            obj, visible = self._hold(obj, visible)
        return self._write(next_tensordict, obj, obstacles, visible)

    def _reset(self, tensordict: TensorDictBase | None, tensordict_reset: TensorDictBase) -> TensorDictBase:
        obj, obstacles, visible = self._boxes(tensordict_reset)
        if self.hold_unseen:
            mask = None if tensordict is None else tensordict.get("_reset", None)
            if mask is not None and self._held is not None and self._held[0].shape == obj.shape:
                m = mask.reshape(visible.shape)         # reset envs start afresh, the others keep their hold
                held_obj, held_visible = self._hold(obj, visible)
                obj, visible = torch.where(m[..., None], obj, held_obj), torch.where(m, visible, held_visible)
            self._held = (obj, visible)
        return self._write(tensordict_reset, obj, obstacles, visible)

    # ------------------------------------------------------------------------------- tensordict (stateless)
    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        return _call_root_and_next(self, tensordict, self._stateless)

    def transform_observation_spec(self, observation_spec: TensorSpec) -> TensorSpec:
        boxes = observation_spec[self.in_keys[0]]
        lead, dev = tuple(boxes.shape[:-2]), boxes.device
        if not self.keep_object_box:
            observation_spec[self.out_keys[0]] = Unbounded((*lead, 4), dtype=torch.float32, device=dev)
        observation_spec[self.out_keys[1]] = Unbounded((*lead, len(self.obstacle_groups), 4), dtype=torch.float32,
                                                       device=dev)
        if self.collision_key is not None:
            observation_spec[self.collision_key] = Categorical(2, (*lead, 1), dtype=torch.bool, device=dev)
        return observation_spec

    def __repr__(self) -> str:
        return (f"{type(self).__name__}(object_slots={self.object_slots}, obstacle_groups={self.obstacle_groups}, "
                f"threshold={self.threshold}, plane_z={self.plane_z}, obstacle_tops={self.obstacle_tops}, "
                f"keep_object_box={self.keep_object_box})")
