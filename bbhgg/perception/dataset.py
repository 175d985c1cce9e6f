"""The self-supervised object dataset (paper Table I): top views of random boxes, cylinders and cubes.

One compiled MuJoCo model holds every object the generator can place (3 rectangles, 2 cylinders, 1 cube as
mocap bodies); an image re-poses, re-sizes and re-colours them (``mocap_pos``/``mocap_quat``,
``model.geom_size``, ``model.geom_rgba``) and parks the unused ones off view, so nothing is recompiled per image.
The camera, lights and flat background are those of the push tasks (``bbhgg.envs.scene``), with the table and
arm absent, at 64 x 64 by default.

Per image (paper Table I; sizes are MuJoCo half extents, as in the authors' code):

* rectangles: ``k in {0, 1, 2, 3}`` with ``p = (0.3, 0.2, 0.3, 0.2)``; half height U(0.02, 0.035), half width
  U(0.02, 0.04), half length U(0.08, 0.25); yaw 0 or 90 deg; centred so that they lie on the table square;
* cylinders: ``U{0 .. min(2, 4 - k)}``; radius U(0.035, 0.08), half height U(0.02, 0.035), tilted U(0, 180) deg
  about x and about y;
* cubes: ``U{0 .. min(1, remaining)}``; half side U(0.02, 0.035), rotated U(0, 90) deg about x, y and z;
* cylinders and cubes are rejection-sampled (100 tries) against the rectangles with a 0.01 margin; one that
  finds no place is left out (the authors' code crashed there);
* colours: distinct, from red, blue, purple, yellow (random start, then the next unused), as the tasks' puck and
  obstacles.

**Edge option (a deviation from Table I, off by default).** No object of the Table I layouts touches or crosses
the picture edge (the centres keep every footprint inside the 0.5 m table square, and the 0.553 m picture adds a
margin of at least ~2 px), but FetchMovingCom's 0.6 m purple wall crosses the left and right edges and touches
the bottom one, and an encoder trained on Table I scenes boxes a third of it, 4.4 px off (``docs/perception.md``,
"Why the two misses"). ``edge_fraction > 0`` places each object with that probability against one of the four
picture edges (drawn uniformly): its outermost point towards that edge, as the camera sees it at that point's
height, stops up to 8 mm (~1 px) inside the edge or lies beyond it by up to half of the object's extent across
the edge (``_EDGE_INSIDE``, ``_EDGE_OUTSIDE``), so at least half of it stays in view; along the edge it is
placed uniformly within the picture. Cylinders and cubes use their exact rotated extents there (not the
bounding-sphere ``reach``) and are still rejection-sampled against the rectangles. ``rect_max_half_length``
(Table I: 0.25) lets rectangles be longer, up to about the picture's half width (0.28 m reaches past both edges
when centred, as the wall; a rectangle longer than the table square is centred on it). The ground truth needs
nothing special: boxes, presence and segmentation come from the rendered segmentation, which the
picture cuts. With both options at their defaults no extra random number is drawn, so the dataset (and the
fingerprint in ``progress.json``) is exactly the Table I one.

Saved beside the uint8 images, for evaluation only (never for training): the segmentation (``masks``: 0 =
background, ``1 + slot``), the boxes of each object's visible pixels in normalised image units
(``align_corners=True``: ``(cx, cy, sx, sy)``, cx right, cy down), ``present``, ``colour`` and ``shape``.
Images are seeded one by one (``numpy.random.default_rng([seed, index])``), so a resumed run writes exactly what
an uninterrupted one would.
"""
from __future__ import annotations

import json
import os
import time
from dataclasses import dataclass, field
from pathlib import Path

import mujoco
import numpy as np
from scipy.spatial.transform import Rotation

from bbhgg.envs.scene import BACKGROUND_RGBA, CAMERA_NAME
from bbhgg.envs.tasks import OBSTACLE_COLOURS, RED

__all__ = ["ObjectSceneRenderer", "ObjectDataset", "generate_dataset", "COLOURS", "SHAPES", "MAX_OBJECTS",
           "picture_half"]

COLOURS = (RED, *OBSTACLE_COLOURS)          # red, blue, purple, yellow
SHAPES = ("rectangle", "cylinder", "cube")
MAX_OBJECTS = 4
_SLOTS = (("rect0", "box"), ("rect1", "box"), ("rect2", "box"), ("cyl0", "cylinder"), ("cyl1", "cylinder"),
          ("cube0", "box"))
_TABLE = np.array([1.3, 0.75])
_HALF = 0.25
_TOP = 0.40
_PARK = np.array([10.0, 10.0, 0.0])
_FILES = ("images", "masks", "boxes", "present", "colour", "shape")
_CAMERA_POS = (1.3, 0.75, 2.5)             # the push tasks' top camera, looking straight down
_FOVY = 15.0
_RECT_MAX_HALF_LENGTH = 0.25               # Table I
_EDGE_INSIDE = 0.008                       # an edge object's outer face stops at most this far inside the edge (m)
_EDGE_OUTSIDE = 0.5                        # ... or lies beyond it by at most this fraction of its extent across it


def picture_half(z: float) -> float:
    """Half width (m) of what the top camera sees at height ``z`` (the picture is square)."""
    return (_CAMERA_POS[2] - z) * np.tan(np.radians(_FOVY) / 2)


@dataclass
class Scene:
    """One sampled image layout: per placed object its slot, shape, colour, pose and half size."""

    slots: list
    shapes: list
    colours: list
    pos: list
    quat: list
    size: list
    edge: list = field(default_factory=list)   # per object: the picture edge it was placed against (-x, +x, -y,
    #                                            +y as 0..3; x right, y up in the world), -1 if none


def _edge_centre(rng: np.random.Generator, half_xy: np.ndarray, top) -> tuple[np.ndarray, int]:
    """A centre putting an object of footprint half extents ``half_xy`` against a random picture edge (module
    docstring, "Edge option"), and the edge; ``top(side)`` (or a number) is the height of the object's outermost
    point towards that edge, where the camera sees it."""
    side = int(rng.integers(4))
    axis, sign = side // 2, (1.0 if side % 2 else -1.0)
    p = picture_half(top(side) if callable(top) else top)
    beyond = rng.uniform(-_EDGE_INSIDE, _EDGE_OUTSIDE * 2 * half_xy[axis])
    centre = _TABLE + rng.uniform(-1, 1, 2) * np.maximum(p - half_xy, 0.0)
    centre[axis] = _TABLE[axis] + sign * (p + beyond - half_xy[axis])
    return centre, side


def _support(shape: int, size, rm: np.ndarray, side: int) -> np.ndarray:
    """Offset from the centre of the point of a rotated cylinder (``shape`` 1) or box that lies furthest towards
    picture edge ``side`` (its coordinate along that axis is the shape's half extent there)."""
    d = np.zeros(3)
    d[side // 2] = 1.0 if side % 2 else -1.0
    if shape == 1:
        a = rm[:, 2]
        ad = float(a @ d)
        rad = d - ad * a
        norm = np.linalg.norm(rad)
        return np.sign(ad) * size[1] * a + (size[0] * rad / norm if norm > 1e-9 else 0.0)
    return rm @ (np.sign(rm.T @ d) * np.asarray(size))


def sample_scene(rng: np.random.Generator, *, edge_fraction: float = 0.0,
                 rect_max_half_length: float = _RECT_MAX_HALF_LENGTH) -> Scene:
    """Sample one layout per paper Table I (with the defaults), or with the edge option (module docstring)."""
    n_rect = int(rng.choice(4, p=(0.3, 0.2, 0.3, 0.2)))
    n_cyl = int(rng.integers(0, min(2, MAX_OBJECTS - n_rect) + 1))
    n_cube = int(rng.integers(0, min(1, MAX_OBJECTS - n_rect - n_cyl) + 1))
    scene = Scene([], [], [], [], [], [])
    footprints = []
    for i in range(n_rect):
        hz, hw, hl = rng.uniform(0.02, 0.035), rng.uniform(0.02, 0.04), rng.uniform(0.08, rect_max_half_length)
        yaw = bool(rng.integers(2))
        half_xy = np.array([hw, hl]) if yaw else np.array([hl, hw])
        side = -1
        if edge_fraction > 0 and rng.random() < edge_fraction:
            centre, side = _edge_centre(rng, half_xy, _TOP + 2 * hz)
        else:                                       # (Table I: half_xy <= _HALF, the maximum changes nothing)
            centre = _TABLE + rng.uniform(-1, 1, 2) * np.maximum(_HALF - half_xy, 0.0)
        scene.edge.append(side)
        scene.slots.append(i)
        scene.shapes.append(0)
        scene.pos.append([*centre, _TOP + hz])
        scene.quat.append([1.0, 0.0, 0.0, 0.0])
        scene.size.append([*half_xy, hz])          # yaw 90: the box is built with swapped x/y extents instead
        footprints.append((centre, half_xy))
    others = [(3 + j, 1) for j in range(n_cyl)] + [(5, 2) for _ in range(n_cube)]
    for slot, shape in others:
        if shape == 1:
            r, hz = rng.uniform(0.035, 0.08), rng.uniform(0.02, 0.035)
            rot = Rotation.from_euler("xy", rng.uniform(0, 180, 2), degrees=True)
            size, reach = [r, hz, 0.0], max(r, hz)
        else:
            h = rng.uniform(0.02, 0.035)
            rot = Rotation.from_euler("xyz", rng.uniform(0, 90, 3), degrees=True)
            size, reach = [h, h, h], h * np.sqrt(3)
        z = _TOP + size[1] if shape == 1 else _TOP + reach
        half_xy, side = np.array([reach, reach]), -1
        if edge_fraction > 0 and rng.random() < edge_fraction:
            rm = rot.as_matrix()                    # exact world half extents of the rotated shape
            ext = (np.abs(rm[:, 2]) * size[1] + size[0] * np.sqrt(np.clip(1 - rm[:, 2] ** 2, 0, None))
                   if shape == 1 else np.abs(rm) @ np.asarray(size))
            half_xy = ext[:2]
            height = lambda side, rm=rm, size=size, shape=shape: z + _support(shape, size, rm, side)[2]  # noqa: E731
            for _ in range(100):
                centre, side = _edge_centre(rng, half_xy, height)
                if all(np.any(np.abs(centre - c) > h2 + half_xy + 0.01) for c, h2 in footprints):
                    break
            else:
                continue
        else:
            for _ in range(100):
                centre = _TABLE + rng.uniform(-1, 1, 2) * (_HALF - reach)
                if all(np.any(np.abs(centre - c) > h2 + reach + 0.01) for c, h2 in footprints):
                    break
            else:
                continue
        x, y, zq, w = rot.as_quat()                 # scipy is (x, y, z, w); MuJoCo is (w, x, y, z)
        scene.slots.append(slot)
        scene.shapes.append(shape)
        scene.pos.append([*centre, z])
        scene.quat.append([w, x, y, zq])
        scene.size.append(size)
        scene.edge.append(side)
        footprints.append((centre, half_xy))
    start = int(rng.integers(len(COLOURS)))
    scene.colours = [(start + k) % len(COLOURS) for k in range(len(scene.slots))]
    return scene


class ObjectSceneRenderer:
    """The compiled object scene and its renderer: ``render(scene) -> (image, mask)``.

    Args:
        size (int): image height and width. Defaults to 64.

    Examples:
        >>> r = ObjectSceneRenderer(32)  # doctest: +SKIP
        >>> img, mask = r.render(sample_scene(np.random.default_rng(0)))  # doctest: +SKIP
        >>> img.shape, img.dtype, int(mask.max()) <= 4  # doctest: +SKIP
        ((32, 32, 3), dtype('uint8'), True)
    """

    def __init__(self, size: int = 64) -> None:
        if size <= 1:
            raise ValueError(f"size must be at least 2, got {size}")
        from dm_control import mjcf

        root = mjcf.RootElement(model="objects")
        root.visual.quality.shadowsize = 0
        root.visual.headlight.active = 0
        flat = root.asset.add("material", name="flat", specular=0, shininess=0, reflectance=0)
        wb = root.worldbody
        wb.add("light", name="light0", directional=True, castshadow=False, pos=[0, 0, 4], dir=[0, 0, -1],
               ambient=[0.2] * 3, diffuse=[0.8] * 3, specular=[0.0] * 3)
        wb.add("geom", name="background", type="plane", pos=[1.3, 0.75, _TOP - 0.002], size=[3, 3, 1],
               rgba=BACKGROUND_RGBA, material=flat, contype=0, conaffinity=0)
        for name, kind in _SLOTS:
            b = wb.add("body", name=name, mocap=True, pos=list(_PARK))
            b.add("geom", name=name, type=kind, size=[0.05, 0.05, 0.05] if kind == "box" else [0.05, 0.05],
                  material=flat, rgba=[1, 1, 1, 1], contype=0, conaffinity=0)
        wb.add("camera", name=CAMERA_NAME, pos=list(_CAMERA_POS), xyaxes=[1, 0, 0, 0, 1, 0], fovy=_FOVY)
        self.model = mujoco.MjModel.from_xml_string(root.to_xml_string(), root.get_assets())
        self.data = mujoco.MjData(self.model)
        self.size = int(size)
        self._geoms = [mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_GEOM, n) for n, _ in _SLOTS]
        self._mocap = [int(self.model.body_mocapid[mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_BODY, n)])
                       for n, _ in _SLOTS]
        self.model.geom_rbound[self._geoms] = 1.0
        self._renderer = mujoco.Renderer(self.model, self.size, self.size)
        self._seg = mujoco.Renderer(self.model, self.size, self.size)
        self._seg.enable_segmentation_rendering()
        self._camera = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_CAMERA, CAMERA_NAME)

    def pose(self, scene: Scene) -> None:
        m, d = self.model, self.data
        d.mocap_pos[:] = _PARK
        d.mocap_quat[:] = [1, 0, 0, 0]
        for k, slot in enumerate(scene.slots):
            g, mc = self._geoms[slot], self._mocap[slot]
            d.mocap_pos[mc] = scene.pos[k]
            d.mocap_quat[mc] = scene.quat[k]
            m.geom_size[g] = scene.size[k]
            m.geom_rgba[g] = COLOURS[scene.colours[k]]
        mujoco.mj_kinematics(m, d)
        mujoco.mj_camlight(m, d)

    def render(self, scene: Scene) -> tuple[np.ndarray, np.ndarray]:
        """``(image [H, W, 3] uint8, mask [H, W] uint8)``; mask value ``1 + k`` for the scene's k-th object."""
        self.pose(scene)
        self._renderer.update_scene(self.data, camera=self._camera)
        image = self._renderer.render().copy()
        self._seg.update_scene(self.data, camera=self._camera)
        seg = self._seg.render()[..., 0]                 # geom id per pixel, -1 for none
        mask = np.zeros(seg.shape, dtype=np.uint8)
        for k, slot in enumerate(scene.slots):
            mask[seg == self._geoms[slot]] = k + 1
        return image, mask

    def close(self) -> None:
        self._renderer.close()
        self._seg.close()


def mask_boxes(mask: np.ndarray, n: int = MAX_OBJECTS) -> tuple[np.ndarray, np.ndarray]:
    """Boxes ``[n, 4]`` ``(cx, cy, sx, sy)`` (normalised, align_corners) of the pixels of objects 1..n, and presence.

    A box spans its pixels' centres, so a one-pixel object has half size 0.
    """
    h, w = mask.shape
    boxes = np.zeros((n, 4), dtype=np.float32)
    present = np.zeros(n, dtype=bool)
    for k in range(n):
        rows, cols = np.nonzero(mask == k + 1)
        if len(rows) == 0:
            continue
        present[k] = True
        u0, u1 = cols.min() / (w - 1) * 2 - 1, cols.max() / (w - 1) * 2 - 1
        v0, v1 = rows.min() / (h - 1) * 2 - 1, rows.max() / (h - 1) * 2 - 1
        boxes[k] = [(u0 + u1) / 2, (v0 + v1) / 2, (u1 - u0) / 2, (v1 - v0) / 2]
    return boxes, present


class ObjectDataset:
    """A generated dataset folder, memory-mapped: ``images [N, H, W, 3] uint8`` and the evaluation-only arrays.

    Raises:
        FileNotFoundError / ValueError: a folder that is not a complete dataset (say what is missing or how far
            a half-written one got).
    """

    def __init__(self, folder: str | Path) -> None:
        folder = Path(folder)
        meta = folder / "progress.json"
        if not meta.exists():
            raise FileNotFoundError(f"{folder} is not a dataset folder (no progress.json)")
        self.meta = json.loads(meta.read_text())
        if self.meta["done"] < self.meta["n"]:
            raise ValueError(f"{folder} is half written: {self.meta['done']} of {self.meta['n']} images; rerun "
                             "generate_dataset with the same folder to resume")
        for name in _FILES:
            setattr(self, name, np.load(folder / f"{name}.npy", mmap_mode="r"))

    def __len__(self) -> int:
        return int(self.meta["n"])


def generate_dataset(folder: str | Path, n: int = 38_400, *, seed: int = 0, size: int = 64, chunk: int = 256,
                     progress: bool = True, edge_fraction: float = 0.0,
                     rect_max_half_length: float = _RECT_MAX_HALF_LENGTH) -> ObjectDataset:
    """Render ``n`` images into ``folder`` (resumable: rerun with the same arguments after a kill).

    Args:
        folder: output folder (created).
        n: number of images. Defaults to 38 400.

    Keyword Args:
        seed (int): dataset seed. Defaults to 0.
        size (int): image size. Defaults to 64.
        chunk (int): images between progress saves. Defaults to 256.
        progress (bool): print a progress line per chunk. Defaults to True.
        edge_fraction (float): probability that an object is placed against a picture edge (the module
            docstring's "Edge option", a deviation from Table I). Defaults to 0 (Table I).
        rect_max_half_length (float): largest half length of a rectangle. Defaults to 0.25 (Table I).

    Raises:
        ValueError: ``n`` not positive, an option out of range, or a folder holding a dataset of other arguments.
    """
    if n <= 0:
        raise ValueError(f"n must be positive, got {n}")
    if not 0.0 <= edge_fraction <= 1.0:
        raise ValueError(f"edge_fraction must be in [0, 1], got {edge_fraction}")
    if not 0.08 <= rect_max_half_length <= 0.5:
        raise ValueError(f"rect_max_half_length must be in [0.08, 0.5] m, got {rect_max_half_length}")
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    meta_path = folder / "progress.json"
    args = {"n": int(n), "seed": int(seed), "size": int(size)}
    # the options enter the fingerprint only when they deviate from Table I, so Table I folders keep theirs
    if edge_fraction != 0.0:
        args["edge_fraction"] = float(edge_fraction)
    if rect_max_half_length != _RECT_MAX_HALF_LENGTH:
        args["rect_max_half_length"] = float(rect_max_half_length)
    if meta_path.exists():
        meta = json.loads(meta_path.read_text())
        held = {k: v for k, v in meta.items() if k != "done"}
        if held != args:
            raise ValueError(f"{folder} holds a dataset of {held}, not {args}")
        mode = "r+"
    else:
        if any((folder / f"{f}.npy").exists() for f in _FILES):
            raise ValueError(f"{folder} has dataset arrays but no progress.json: a broken folder; remove it")
        meta, mode = {**args, "done": 0}, "w+"
    shapes = {"images": ((n, size, size, 3), np.uint8), "masks": ((n, size, size), np.uint8),
              "boxes": ((n, MAX_OBJECTS, 4), np.float32), "present": ((n, MAX_OBJECTS), bool),
              "colour": ((n, MAX_OBJECTS), np.int8), "shape": ((n, MAX_OBJECTS), np.int8)}
    arrays = {k: np.lib.format.open_memmap(folder / f"{k}.npy", mode=mode, dtype=dt, shape=sh)
              for k, (sh, dt) in shapes.items()}
    renderer = ObjectSceneRenderer(size)
    t0, start = time.perf_counter(), meta["done"]
    for i in range(start, n):
        scene = sample_scene(np.random.default_rng([seed, i]), edge_fraction=edge_fraction,
                             rect_max_half_length=rect_max_half_length)
        image, mask = renderer.render(scene)
        boxes, present = mask_boxes(mask)
        arrays["images"][i], arrays["masks"][i] = image, mask
        arrays["boxes"][i], arrays["present"][i] = boxes, present
        colour = np.full(MAX_OBJECTS, -1, np.int8)
        shape = np.full(MAX_OBJECTS, -1, np.int8)
        colour[:len(scene.colours)], shape[:len(scene.shapes)] = scene.colours, scene.shapes
        arrays["colour"][i], arrays["shape"][i] = colour, shape
        if (i + 1) % chunk == 0 or i + 1 == n:
            for a in arrays.values():
                a.flush()
            meta["done"] = i + 1
            tmp = folder / ".progress.json.tmp"
            tmp.write_text(json.dumps(meta))
            os.replace(tmp, meta_path)
            if progress:
                rate = (i + 1 - start) / (time.perf_counter() - t0)
                print(f"dataset {folder.name}: {i + 1}/{n} images ({rate:.0f}/s, {(n - i - 1) / rate:.0f} s left)",
                      flush=True)
    renderer.close()
    del arrays
    return ObjectDataset(folder)
