"""Camera model of a straight-down top camera: maps between pixels, normalised image units and table metres.

Pixel coordinates ``(u, v)`` are continuous: ``u`` is the column (to the right, world +x), ``v`` the row
(downwards, world -y), and pixel ``i`` spans ``[i, i + 1)`` with its centre at ``i + 0.5``. Normalised image
units follow ``torch.nn.functional.affine_grid(..., align_corners=True)`` (the BboxEncoder's convention):
``-1`` and ``+1`` are the centres of the first and last pixel. A box is ``(x, y, hx, hy)`` in either system.

All functions work on numpy arrays and torch tensors alike (only arithmetic is used); the last axis holds the
coordinates.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

__all__ = ["TopDownCamera"]


@dataclass(frozen=True)
class TopDownCamera:
    """A pinhole camera at ``pos`` looking straight down (image right = +x, image up = +y).

    Args:
        pos: camera position (x, y, z), metres.
        fovy: vertical field of view, degrees.
        width: image width, pixels.
        height: image height, pixels.
        plane_z: default height of the plane the mapping is made on (the table top).

    Examples:
        >>> cam = TopDownCamera(pos=(1.3, 0.75, 2.5), fovy=15.0, width=64, height=64, plane_z=0.4)
        >>> import numpy as np
        >>> np.round(cam.world_to_pixel(np.array([1.3, 0.75])), 3)
        array([32., 32.])
        >>> float(round(cam.metres_per_pixel(), 5))
        0.00864
    """

    pos: tuple[float, float, float]
    fovy: float
    width: int
    height: int
    plane_z: float = 0.4

    def half_extent_y(self, z: float | None = None) -> float:
        """Half of the visible extent along world y (image vertical) at height ``z``, metres."""
        z = self.plane_z if z is None else z
        return (self.pos[2] - z) * math.tan(math.radians(self.fovy) / 2.0)

    def half_extent_x(self, z: float | None = None) -> float:
        return self.half_extent_y(z) * self.width / self.height

    def metres_per_pixel(self, z: float | None = None) -> float:
        return 2.0 * self.half_extent_y(z) / self.height

    # pixels <-> world -----------------------------------------------------------------------------------
    def world_to_pixel(self, xy, z: float | None = None):
        """World (x, y) at height ``z`` -> continuous pixel (u, v)."""
        x, y = xy[..., 0], xy[..., 1]
        u = (x - self.pos[0]) / (2 * self.half_extent_x(z)) * self.width + self.width / 2
        v = (self.pos[1] - y) / (2 * self.half_extent_y(z)) * self.height + self.height / 2
        return _stack(xy, u, v)

    def pixel_to_world(self, uv, z: float | None = None):
        """Continuous pixel (u, v) -> world (x, y) on the plane at height ``z``."""
        u, v = uv[..., 0], uv[..., 1]
        x = self.pos[0] + (u - self.width / 2) / self.width * 2 * self.half_extent_x(z)
        y = self.pos[1] - (v - self.height / 2) / self.height * 2 * self.half_extent_y(z)
        return _stack(uv, x, y)

    # normalised (align_corners=True) <-> pixels --------------------------------------------------------------
    def normalized_to_pixel(self, nxy):
        u = (nxy[..., 0] + 1) / 2 * (self.width - 1) + 0.5
        v = (nxy[..., 1] + 1) / 2 * (self.height - 1) + 0.5
        return _stack(nxy, u, v)

    def pixel_to_normalized(self, uv):
        nx = (uv[..., 0] - 0.5) / (self.width - 1) * 2 - 1
        ny = (uv[..., 1] - 0.5) / (self.height - 1) * 2 - 1
        return _stack(uv, nx, ny)

    # boxes ---------------------------------------------------------------------------------------------------
    def normalized_box_to_world(self, box, z: float | None = None):
        """(cx, cy, sx, sy) in normalised image units -> (x, y, hx, hy) in metres on the plane at ``z``."""
        centre = self.pixel_to_world(self.normalized_to_pixel(box[..., :2]), z)
        mx = 2 * self.half_extent_x(z) / self.width * (self.width - 1) / 2
        my = 2 * self.half_extent_y(z) / self.height * (self.height - 1) / 2
        return _cat(box, centre, box[..., 2] * mx, box[..., 3] * my)

    def silhouette_box_to_world(self, box, top, z: float | None = None):
        """The footprint (x, y, hx, hy) in metres of an upright object of height ``top`` above the plane at ``z``
        whose image silhouette is the box ``(cx, cy, sx, sy)`` (normalised image units).

        Seen from above in perspective, an object's top face spreads away from the image centre: per axis, the
        silhouette's edge on the far side of the image centre is the top face's edge (mapped on the plane
        ``z + top``), the edge on the near side is the foot of the side face that looks at the camera (mapped on
        the plane ``z``). An object across the image centre shows its top face's edges on both sides.
        ``top = 0`` gives :meth:`normalized_box_to_world`.

        Args:
            box: ``[..., 4]`` silhouette boxes.
            top: the object's height above the plane, metres; a number or an array broadcasting with ``box[..., 0]``.
            z: the plane the object stands on; defaults to the camera's ``plane_z``.

        Examples:
            >>> import numpy as np
            >>> cam = TopDownCamera(pos=(0.0, 0.0, 4.0), fovy=30.0, width=64, height=64, plane_z=0.0)
            >>> foot = np.array([0.5, 0.0, 0.1, 0.1])     # a 20 cm cube's footprint, 0.5 m off the centre in x
            >>> # its silhouette: the near edge (x = 0.4) at the floor, the far one (x = 0.6) at the top (z = 0.2)
            >>> near = cam.world_box_to_normalized(np.array([0.4, 0.0, 0.0, 0.0]))[0]
            >>> far = cam.world_box_to_normalized(np.array([0.6, 0.0, 0.0, 0.0]), z=0.2)[0]
            >>> ey = cam.world_box_to_normalized(np.array([0.0, 0.1, 0.0, 0.0]), z=0.2)[1]  # across the centre in y
            >>> sil = np.array([(near + far) / 2, 0.0, (far - near) / 2, abs(ey)])
            >>> np.round(cam.silhouette_box_to_world(sil, 0.2), 6)
            array([0.5, 0. , 0.1, 0.1])
            >>> np.round(cam.normalized_box_to_world(sil), 4)   # on the floor plane the box is too big
            array([0.5158, 0.    , 0.1158, 0.1053])
        """
        z0 = self.plane_z if z is None else z
        lo, hi = box[..., :2] - box[..., 2:], box[..., :2] + box[..., 2:]
        # normalised units are proportional to the offset from the image centre; on the plane at height h the
        # offset in metres is (camera height - h) * that: scale the edges on the far side by (d - top) / d
        shrink = 1 - _as_array(box, top)[..., None] / (self.pos[2] - z0)
        lo, hi = _where(box, lo < 0, lo * shrink, lo), _where(box, hi > 0, hi * shrink, hi)
        return self.normalized_box_to_world(_cat(box, (lo + hi) / 2, (hi - lo)[..., 0] / 2, (hi - lo)[..., 1] / 2),
                                            z0)

    def world_box_to_normalized(self, box, z: float | None = None):
        """(x, y, hx, hy) in metres on the plane at ``z`` -> (cx, cy, sx, sy) in normalised image units."""
        centre = self.pixel_to_normalized(self.world_to_pixel(box[..., :2], z))
        mx = 2 * self.half_extent_x(z) / self.width * (self.width - 1) / 2
        my = 2 * self.half_extent_y(z) / self.height * (self.height - 1) / 2
        return _cat(box, centre, box[..., 2] / mx, box[..., 3] / my)


def _stack(like, a, b):
    if hasattr(like, "new_empty"):  # torch
        import torch

        return torch.stack([a, b], dim=-1)
    import numpy as np

    return np.stack([a, b], axis=-1)


def _cat(like, centre, a, b):
    if hasattr(like, "new_empty"):
        import torch

        return torch.cat([centre, torch.stack([a, b], dim=-1)], dim=-1)
    import numpy as np

    return np.concatenate([centre, np.stack([a, b], axis=-1)], axis=-1)


def _as_array(like, x):
    if hasattr(like, "new_empty"):
        import torch

        return torch.as_tensor(x, dtype=like.dtype, device=like.device)
    import numpy as np

    return np.asarray(x, dtype=np.float64)


def _where(like, cond, a, b):
    if hasattr(like, "new_empty"):
        import torch

        return torch.where(cond, a, b)
    import numpy as np

    return np.where(cond, a, b)
