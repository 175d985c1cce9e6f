"""MONet's masks of a set of images, stored once as a uint8 memmap (the BboxEncoder's training targets).

The authors stored ``[image, 6 masks as RGB]`` as float64 (about 13 GB for 19 200 images); here the masks are
``uint8 [N, K + 1, H, W]`` (mask x 255, rounded: 0.2 % resolution), 472 MB for 19 200 images of 64 x 64, and
the images stay in the dataset. Writing is chunked and resumable: ``masks.json`` records how many rows are
done and which MONet weights (SHA-256 of the file) wrote them.
"""
from __future__ import annotations

import hashlib
import json
import os
import time
from pathlib import Path

import numpy as np
import torch

from bbhgg.perception.monet import MONet, images_to_float

__all__ = ["MaskStore", "prepare_masks", "file_sha256"]


def file_sha256(path: str | Path) -> str:
    """SHA-256 of a file's bytes."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


class MaskStore:
    """A finished mask folder: ``masks`` ``uint8 [N, K + 1, H, W]`` memory-mapped; :meth:`get` gives floats.

    Args:
        folder: the folder :func:`prepare_masks` wrote.

    Raises:
        FileNotFoundError: no ``masks.json``.
        ValueError: a half-written folder.

    Examples:
        >>> store = MaskStore(".cache/perception/bbox")  # doctest: +SKIP
        >>> store.get(np.arange(4)).shape  # doctest: +SKIP
        torch.Size([4, 6, 64, 64])
    """

    def __init__(self, folder: str | Path) -> None:
        folder = Path(folder)
        meta = folder / "masks.json"
        if not meta.exists():
            raise FileNotFoundError(f"{folder} holds no MONet masks (no masks.json)")
        self.meta = json.loads(meta.read_text())
        if self.meta["done"] < self.meta["n"]:
            raise ValueError(f"{folder}: masks half written ({self.meta['done']} of {self.meta['n']}); rerun "
                             "prepare_masks to resume")
        self.masks = np.load(folder / "masks.npy", mmap_mode="r")

    def __len__(self) -> int:
        return int(self.meta["n"])

    def get(self, idx) -> torch.Tensor:
        """Float masks ``[len(idx), K + 1, H, W]`` in [0, 1] of rows ``idx``."""
        return torch.from_numpy(np.asarray(self.masks[idx])).float().div_(255.0)


def prepare_masks(monet: MONet, images: np.ndarray, folder: str | Path, *, monet_sha: str, batch: int = 64,
                  chunk: int = 1024, progress: bool = True) -> MaskStore:
    """Run ``monet`` over ``images`` (``uint8 [N, H, W, 3]``) into ``folder/masks.npy``; resumable.

    Args:
        monet: the trained MONet (put in eval mode here).
        images: the images.
        folder: output folder.

    Keyword Args:
        monet_sha (str): identity of the MONet weights (:func:`file_sha256` of its file); a folder written by
            other weights or for another number of images is rejected.
        batch (int): images per forward pass. Defaults to 64.
        chunk (int): rows between progress saves. Defaults to 1024.
        progress (bool): print a line per chunk. Defaults to True.

    Raises:
        ValueError: the folder holds masks of other weights or another image count.
    """
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    n, h, w = len(images), images.shape[1], images.shape[2]
    k = monet.cfg.slots
    meta_path = folder / "masks.json"
    args = {"n": int(n), "slots": int(k), "size": [int(h), int(w)], "monet_sha": monet_sha}
    if meta_path.exists():
        meta = json.loads(meta_path.read_text())
        if {key: meta[key] for key in args} != args:
            raise ValueError(f"{folder} holds masks of {({key: meta[key] for key in args})}, not {args}; "
                             "delete masks.npy and masks.json to recompute")
        mode = "r+"
    else:
        meta, mode = {**args, "done": 0}, "w+"
    arr = np.lib.format.open_memmap(folder / "masks.npy", mode=mode, dtype=np.uint8, shape=(n, k, h, w))
    monet.eval()
    t0, start = time.perf_counter(), meta["done"]
    i = start
    while i < n:
        stop = min(n, i + chunk)
        for j in range(i, stop, batch):
            x = images_to_float(torch.from_numpy(np.ascontiguousarray(images[j:min(stop, j + batch)])))
            arr[j:j + len(x)] = monet.masks(x).mul_(255.0).round_().clamp_(0, 255).to(torch.uint8).numpy()
        arr.flush()
        meta["done"] = i = stop
        tmp = folder / ".masks.json.tmp"
        tmp.write_text(json.dumps(meta))
        os.replace(tmp, meta_path)
        if progress:
            rate = (i - start) / max(time.perf_counter() - t0, 1e-9)
            print(f"masks: {i}/{n} images ({rate:.0f}/s, {(n - i) / rate:.0f} s left)", flush=True)
    del arr
    return MaskStore(folder)
