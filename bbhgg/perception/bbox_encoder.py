"""The BboxEncoder (paper Sec. V-B3, eq. 7-10): per-slot boxes and presence from one top-view image.

**Boxes.** A slot's box is ``(px, py, sx, sy)`` in normalised image units (``affine_grid(align_corners=True)``:
``-1``/``+1`` are the centres of the first/last pixel; x is the column to the right, y the row downwards):
centre ``(px, py)``, half extent ``(sx, sy)``, as the dataset's saved boxes. The spatial transformer's matrix is
``M = [[sx, 0, px], [0, sy, py]]``: :func:`crop` samples the box region of an image into a glimpse, and
:func:`paste`, with ``M^-1 = [[1/sx, 0, -px/sx], [0, 1/sy, -py/sy]]``, puts a glimpse back into the box of an
empty image.

**Network.** ``K = 5`` convolutional blocks, one per slot, each reading the whole image (3x3 stride-2 valid convs,
64 -> 31 -> 15 -> 7; with ``input_pad = p`` the image is first padded by ``p`` pixels on each side, replicating
its border, e.g. 72 -> 35 -> 17 -> 8 for ``p = 4``), are run as one fused conv (the slots' first layers share
the input) and two grouped convs (``groups=K``), which is the same function as K separate blocks, and faster.
They run in the channels_last memory format (:attr:`BboxEncoder.channels_last`), where oneDNN's direct kernels
need no reorder of the 3-channel input; env pixels arrive in that layout anyway (a permuted ``[..., H, W, 3]``),
other inputs (the dataset's NCHW tensors) are converted. The function is the same in either layout, the outputs
agree to fp32 rounding; ``benchmarks/encoder_cost.py --layouts`` times both side by side. Without a gradient on
the CPU, in channels_last, the convs run on a few images at a time (:attr:`BboxEncoder.conv_chunk`), the heads on
the whole batch: a batch of 50 frames' first-layer activations (35 x 35 x 160 floats each, 39 MB) leaves the
caches, a chunk of 4 stays in them. Each image's convolution is its own, and oneDNN's channels_last kernels give
the same numbers bit for bit at any batch size on the CPUs this was checked on (AMD EPYC with AVX2 and with
AVX-512; a test checks it wherever the suite runs); its NCHW kernels do not at a batch of 1, so that layout runs the whole batch.
``benchmarks/encoder_cost.py --chunks`` times chunk sizes side by side.
Three MLP heads shared by the slots map each slot's features to ``z_pos`` (mean, std logit), ``z_dim`` (mean, std
logit; the half size) and the presence logit. Sampling as the authors: ``pos = tanh(z_pos)``, ``scale =
sigmoid(z_dim)``, std ``softplus + 1e-15``, presence a relaxed Bernoulli (temperature 2.5) of the logit
``8.8 tanh(l)``. Deterministic inference (:meth:`BboxEncoder.encode`): ``pres = sigmoid(8.8 tanh(l))``,
``pos = tanh(mean)``, ``scale = sigmoid(mean)``.

**Size.** The authors' blocks are 64/32/32 channels with 256-unit heads (about 37 M multiply-adds per image);
:data:`SMALL_BBOX` uses 32/32/32 and 128 (about 20 M), so that one thread encodes a batch of 32 frames within
the issue's 1 ms per frame (measured: ``docs/perception.md``).

**Loss** (:meth:`BboxEncoder.loss`, eq. 7, per image, averaged over the batch), against MONet's masks ``m_k``
(slot 0 background, slots 1..K matched to encoder slots 1..K), with ``x`` the image:

* fg: ``-sum_k sum_pix log N(x m_k ; pres_k paste(crop(x m_k, b_k), b_k), sigma)``: the slot's masked image,
  cut by its box and pasted back, must reproduce the masked image (object pixels outside the box cost);
* bg (``alpha``, from step ``bg_start``): ``-w_bg sum_pix log N(m_0 ; prod_k (1 - pres_k paste(1, b_k)), sigma)``:
  what no box covers must be background (a box over background costs). ``w_bg = 1/K`` as the authors; the
  product (not the authors' ``1 - sum``) leaves overlapping boxes of overlapping objects unpenalised;
* KL: Bernoulli(pres) against the prior 0.1, and the pre-squash position and size posteriors against N(0, 1);
* PC (``beta``, from step ``pc_start``, eq. 8-10): one random slot ``i`` per batch is cut out of the image
  with its MONet mask and box, pasted at a new centre ``U(-1, 1)^2`` with its half size jittered by
  ``U(-0.02, 0.02)`` (behind the other objects; the hole filled with the background colour), the edited image is
  re-encoded, and the MSE between the other slots' deterministic ``(pres, scale, pos)`` before (detached) and
  after is added with weight ``pc_weight``; the edit carries no gradient.

The authors' code takes a per-pixel logsumexp of the fg, bg and a "cover" term after the bg switch; this
module sums the terms as eq. 7 writes them.
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import torch
import torch.nn.functional as F
from torch import nn

__all__ = ["BboxEncoderConfig", "BboxEncoder", "SMALL_BBOX", "AUTHORS_BBOX", "crop", "paste", "box_theta",
           "load_bbox_encoder", "pixels_to_input"]

_MIN_SCALE = 1e-3


@dataclass(frozen=True)
class BboxEncoderConfig:
    """Sizes and loss settings of :class:`BboxEncoder`.

    Attributes:
        slots: K, the number of object slots.
        channels: channels of each slot's three stride-2 convs.
        hidden: width of the shared heads' hidden layer.
        image_size: height and width of the input images.
        glimpse: side of the spatial transformer's glimpse (crop) in pixels.
        sigma: likelihood std of the reconstructions.
        pres_prior: Bernoulli prior of the presence.
        tau: temperature of the relaxed Bernoulli presence.
        bg_weight: weight of the background term (the authors: 1/K).
        pc_weight: weight of the perceptual cycle-consistency MSE.
        pc_jitter: half range of the half-size jitter of the PC augmentation (eq. 8).
        input_pad: pixels of replicate padding on each side of the input before the valid convs. 0 (the
            trained and shipped encoders): the convs never see the last row and column (64 -> 31 covers rows
            0..62), so an object touching the bottom or right edge is mislocated (docs/perception.md, "Why the
            two misses"). A positive value must let the three convs see every input row: with 64 x 64 images
            4 is the smallest (1, 2 and 3 lose rows 61..63 in a later conv); others are refused. Replicate,
            not zeros: the padded border continues the background and any object cut by the edge, so the first
            conv sees no artificial black frame, and an object touching the edge looks like one crossing it,
            which is what its visible-box target says. 4 gives 8 x 8 features instead of 7 x 7: about 1.3x the
            multiply-adds. Left out of :meth:`to_dict` when 0, so the configs and resume fingerprints of
            encoders trained before the field existed are unchanged.
    """

    slots: int = 5
    channels: tuple[int, int, int] = (32, 32, 32)
    hidden: int = 128
    image_size: int = 64
    glimpse: int = 32
    sigma: float = 0.15
    pres_prior: float = 0.1
    tau: float = 2.5
    bg_weight: float = 0.2
    pc_weight: float = 1000.0
    pc_jitter: float = 0.02
    input_pad: int = 0

    def __post_init__(self) -> None:
        if self.slots < 1:
            raise ValueError(f"slots must be positive, got {self.slots}")
        if not isinstance(self.input_pad, int) or self.input_pad < 0:
            raise ValueError(f"input_pad must be a non-negative int, got {self.input_pad!r}")
        if self._feature_side() < 1:
            raise ValueError(f"image_size {self.image_size} is too small for three stride-2 valid convs")
        if self.glimpse < 2:
            raise ValueError(f"glimpse must be at least 2, got {self.glimpse}")
        if self.input_pad > 0:
            unseen = self.unseen_rows()
            if unseen:
                ok = next((p for p in range(1, 64) if not _unseen_rows(self.image_size, p)), None)
                raise ValueError(f"input_pad={self.input_pad} leaves input rows/columns {unseen} of a "
                                 f"{self.image_size}-pixel image unseen by the three valid stride-2 convs; the "
                                 f"smallest padding that sees all of them is {ok}")

    def _feature_side(self) -> int:
        s = self.image_size + 2 * self.input_pad
        for _ in range(3):
            s = (s - 3) // 2 + 1
        return s

    def unseen_rows(self) -> list[int]:
        """Input rows (and, the same, columns) that no output feature of the three convs depends on."""
        return _unseen_rows(self.image_size, self.input_pad)

    def to_dict(self) -> dict:
        d = asdict(self)
        d["channels"] = list(self.channels)
        if d["input_pad"] == 0:                  # the layout of every encoder trained before the field existed
            del d["input_pad"]
        return d

    @classmethod
    def from_dict(cls, d: dict) -> BboxEncoderConfig:
        d = dict(d)
        d["channels"] = tuple(d["channels"])
        return cls(**d)


def _unseen_rows(size: int, pad: int) -> list[int]:
    """Rows of a ``size``-pixel input, padded by ``pad`` on each side, outside every receptive field of the
    three valid 3x3 stride-2 convs (e.g. ``[63]`` for 64 pixels unpadded)."""
    sides = [size + 2 * pad]
    for _ in range(3):
        sides.append((sides[-1] - 3) // 2 + 1)
    if sides[-1] < 1:
        return list(range(size))
    rows = set(range(sides[-1]))
    for _ in range(3):
        rows = {2 * i + d for i in rows for d in range(3)}
    return sorted(set(range(size)) - {r - pad for r in rows})


#: The size trained in this repo (see the module docstring).
SMALL_BBOX = BboxEncoderConfig()
#: The authors' sizes (64/32/32 channels, 256-unit heads).
AUTHORS_BBOX = BboxEncoderConfig(channels=(64, 32, 32), hidden=256)


# ------------------------------------------------------------------------------------------ spatial transformer
def box_theta(boxes: torch.Tensor) -> torch.Tensor:
    """``[N, 4]`` boxes ``(px, py, sx, sy)`` -> ``[N, 2, 3]`` matrices ``[[sx, 0, px], [0, sy, py]]``."""
    px, py, sx, sy = boxes.unbind(-1)
    z = torch.zeros_like(px)
    return torch.stack([torch.stack([sx, z, px], -1), torch.stack([z, sy, py], -1)], -2)


def crop(images: torch.Tensor, boxes: torch.Tensor, size: int) -> torch.Tensor:
    """Cut each box out of its image: ``[N, C, H, W]``, ``[N, 4]`` -> glimpses ``[N, C, size, size]``.

    Glimpse pixel ``(i, j)`` samples the image (bilinearly, align_corners) at ``p + s * g`` with ``g`` running
    from -1 to 1 over the glimpse, so the glimpse's corner pixels sit on the box's corners.

    Examples:
        >>> img = torch.arange(25.0).reshape(1, 1, 5, 5)
        >>> crop(img, torch.tensor([[0.0, 0.0, 0.5, 0.5]]), 3)   # the middle 3 x 3 of the 5 x 5 image
        tensor([[[[ 6.,  7.,  8.],
                  [11., 12., 13.],
                  [16., 17., 18.]]]])
    """
    n, c = images.shape[:2]
    grid = F.affine_grid(box_theta(boxes), [n, c, size, size], align_corners=True)
    return F.grid_sample(images, grid, mode="bilinear", padding_mode="zeros", align_corners=True)


def paste(glimpses: torch.Tensor, boxes: torch.Tensor, height: int, width: int) -> torch.Tensor:
    """Put each glimpse back into its box of an empty ``height x width`` image (the inverse transform ``M^-1``).

    Outside the box the result is 0 (with a bilinear fall-off one glimpse pixel wide just outside it).

    Examples:
        >>> g = torch.ones(1, 1, 3, 3)
        >>> paste(g, torch.tensor([[0.0, 0.0, 0.5, 0.5]]), 5, 5)[0, 0]
        tensor([[0., 0., 0., 0., 0.],
                [0., 1., 1., 1., 0.],
                [0., 1., 1., 1., 0.],
                [0., 1., 1., 1., 0.],
                [0., 0., 0., 0., 0.]])
    """
    px, py, sx, sy = boxes.unbind(-1)
    sx, sy = sx.clamp_min(_MIN_SCALE), sy.clamp_min(_MIN_SCALE)
    inv = torch.stack([1.0 / sx, 1.0 / sy, -px / sx, -py / sy], -1)
    theta = box_theta(torch.stack([inv[:, 2], inv[:, 3], inv[:, 0], inv[:, 1]], -1))
    n, c = glimpses.shape[:2]
    grid = F.affine_grid(theta, [n, c, height, width], align_corners=True)
    return F.grid_sample(glimpses, grid, mode="bilinear", padding_mode="zeros", align_corners=True)


def pixels_to_input(pixels: torch.Tensor, image_size: int | None = None) -> torch.Tensor:
    """Check env pixels ``uint8 [..., H, W, 3]`` and turn them into float ``[N, 3, H, W]`` in [0, 1].

    Raises:
        ValueError: not uint8, not ``[..., H, W, 3]``, or not ``image_size`` square.
    """
    if not isinstance(pixels, torch.Tensor):
        raise ValueError(f"pixels must be a torch.Tensor, got {type(pixels).__name__}")
    if pixels.dtype != torch.uint8:
        raise ValueError(f"pixels must be uint8 [..., H, W, 3], got dtype {pixels.dtype}")
    if pixels.dim() < 3 or pixels.shape[-1] != 3:
        raise ValueError(f"pixels must be [..., H, W, 3] (RGB, channels last), got shape {tuple(pixels.shape)}")
    if image_size is not None and tuple(pixels.shape[-3:-1]) != (image_size, image_size):
        raise ValueError(f"pixels must be {image_size} x {image_size} for this encoder, got "
                         f"{tuple(pixels.shape[-3:-1])}")
    flat = pixels.reshape(-1, *pixels.shape[-3:])
    return flat.permute(0, 3, 1, 2).float().div_(255.0)


# ------------------------------------------------------------------------------------------------ the network
class BboxEncoder(nn.Module):
    """K per-slot conv blocks + shared heads: image -> per-slot box ``(px, py, sx, sy)`` and presence.

    Args:
        cfg: sizes and loss settings. Defaults to :data:`SMALL_BBOX`.

    Examples:
        >>> torch.manual_seed(0)  # doctest: +ELLIPSIS
        <torch._C.Generator object at ...>
        >>> enc = BboxEncoder(BboxEncoderConfig(image_size=32, channels=(8, 8, 8), hidden=16))
        >>> boxes, pres = enc.encode(torch.rand(2, 3, 32, 32))
        >>> boxes.shape, pres.shape, bool((boxes[..., 2:] > 0).all() and ((pres > 0) & (pres < 1)).all())
        (torch.Size([2, 5, 4]), torch.Size([2, 5]), True)
        >>> x, masks = torch.rand(2, 3, 32, 32), torch.softmax(torch.randn(2, 6, 32, 32), 1)
        >>> bool(enc.loss(x, masks, step=0)["loss"].isfinite())
        True
    """

    #: Run the convs in the channels_last memory format (see the module docstring); False: the NCHW layout
    #: (whatever the input's layout: env pixels arrive channels_last, being a permuted ``[..., H, W, 3]``).
    channels_last: bool = True
    #: Without a gradient on the CPU in channels_last, run the convs on at most this many images at a time (the heads
    #: still see the whole batch), so that the activations stay in the caches; the outputs are the same bit for bit
    #: (see the module docstring). ``None`` or 0: the whole batch at once.
    conv_chunk: int | None = 4

    def __init__(self, cfg: BboxEncoderConfig = SMALL_BBOX) -> None:
        super().__init__()
        self.cfg = cfg
        k, (c1, c2, c3) = cfg.slots, cfg.channels
        self.convs = nn.Sequential(
            nn.Conv2d(3, k * c1, 3, stride=2), nn.ReLU(inplace=True),
            nn.Conv2d(k * c1, k * c2, 3, stride=2, groups=k), nn.ReLU(inplace=True),
            nn.Conv2d(k * c2, k * c3, 3, stride=2, groups=k), nn.ReLU(inplace=True),
        )
        feat = c3 * cfg._feature_side() ** 2
        self.pos_head = nn.Sequential(nn.Linear(feat, cfg.hidden), nn.ReLU(inplace=True), nn.Linear(cfg.hidden, 4))
        self.dim_head = nn.Sequential(nn.Linear(feat, cfg.hidden), nn.ReLU(inplace=True), nn.Linear(cfg.hidden, 4))
        self.pres_head = nn.Sequential(nn.Linear(feat, cfg.hidden), nn.ReLU(inplace=True), nn.Linear(cfg.hidden, 1))

    # ------------------------------------------------------------------------------------------ inference
    def _check(self, x: torch.Tensor) -> None:
        s = self.cfg.image_size
        if x.dim() != 4 or x.shape[1] != 3 or x.shape[2] != s or x.shape[3] != s or not x.is_floating_point():
            raise ValueError(f"BboxEncoder expects float images [B, 3, {s}, {s}] in [0, 1], got {x.dtype} "
                             f"{tuple(x.shape)}")

    def posterior(self, x: torch.Tensor) -> dict[str, torch.Tensor]:
        """Per-slot posterior parameters: ``pos_mean, pos_std, dim_mean, dim_std`` ``[B, K, 2]``, ``pres_logit`` ``[B, K]``."""
        self._check(x)
        b, k = x.shape[0], self.cfg.slots
        p = self.cfg.input_pad
        x = F.pad(x, (p, p, p, p), mode="replicate") if p else x
        x = x.contiguous(memory_format=torch.channels_last if self.channels_last else torch.contiguous_format)
        c = self.conv_chunk
        if c and b > c and self.channels_last and x.device.type == "cpu" and not torch.is_grad_enabled():
            h = torch.cat([self.convs(x[i:i + c]) for i in range(0, b, c)])
        else:
            h = self.convs(x)
        h = h.reshape(b, k, -1)   # reshape reads the logical [B, K * C, H, W] order in any layout
        pos, dim = self.pos_head(h), self.dim_head(h)
        pres = 8.8 * torch.tanh(self.pres_head(h).squeeze(-1))
        return {"pos_mean": pos[..., :2], "pos_std": F.softplus(pos[..., 2:]) + 1e-15,
                "dim_mean": dim[..., :2], "dim_std": F.softplus(dim[..., 2:]) + 1e-15, "pres_logit": pres}

    def encode(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Deterministic boxes ``[B, K, 4]`` ``(px, py, sx, sy)`` and presence ``[B, K]`` of float images ``[B, 3, H, W]``."""
        q = self.posterior(x)
        boxes = torch.cat([torch.tanh(q["pos_mean"]), torch.sigmoid(q["dim_mean"])], dim=-1)
        return boxes, torch.sigmoid(q["pres_logit"])

    @torch.no_grad()
    def encode_pixels(self, pixels: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Boxes ``[..., K, 4]`` and presence ``[..., K]`` of env pixels ``uint8 [..., H, W, 3]`` (no gradient)."""
        x = pixels_to_input(pixels, self.cfg.image_size)
        boxes, pres = self.encode(x)
        lead = pixels.shape[:-3]
        return boxes.reshape(*lead, self.cfg.slots, 4), pres.reshape(*lead, self.cfg.slots)

    # ------------------------------------------------------------------------------------------- training
    def sample(self, q: dict[str, torch.Tensor]) -> tuple[torch.Tensor, torch.Tensor]:
        """Reparameterised boxes ``[B, K, 4]`` and relaxed-Bernoulli presence ``[B, K]`` from :meth:`posterior`."""
        pos = torch.tanh(q["pos_mean"] + q["pos_std"] * torch.randn_like(q["pos_std"]))
        dim = torch.sigmoid(q["dim_mean"] + q["dim_std"] * torch.randn_like(q["dim_std"]))
        u = torch.rand_like(q["pres_logit"]).clamp(1e-6, 1 - 1e-6)
        pres = torch.sigmoid((q["pres_logit"] + u.log() - (-u).log1p()) / self.cfg.tau)
        return torch.cat([pos, dim], -1), pres

    def loss(self, x: torch.Tensor, masks: torch.Tensor, step: int, *, bg_start: int = 0,
             pc_start: int | None = None, background: torch.Tensor | None = None) -> dict[str, torch.Tensor]:
        """Eq. 7 (+ the PC loss of eq. 8-10 from ``pc_start``), averaged over the batch; see the module docstring.

        Args:
            x: float images ``[B, 3, H, W]`` in [0, 1].
            masks: MONet masks ``[B, K + 1, H, W]`` (slot 0 background), floats in [0, 1].
            step: the training step (switches the terms on).

        Keyword Args:
            bg_start (int): first step with the background term (alpha = 1). Defaults to 0.
            pc_start (int, optional): first step with the PC loss; None: never. Defaults to None.
            background (torch.Tensor, optional): ``[3]`` background colour for the PC edit; defaults to the mean
                colour under the batch's background masks.

        Returns:
            ``loss`` and its terms ``fg``, ``bg``, ``kl``, ``pc`` (detached; 0 while a term is off).
        """
        cfg = self.cfg
        b, k, hgt, wid = x.shape[0], cfg.slots, x.shape[2], x.shape[3]
        if masks.shape != (b, k + 1, hgt, wid):
            raise ValueError(f"masks must be [B, K+1={k + 1}, H, W] = {(b, k + 1, hgt, wid)}, got {tuple(masks.shape)}")
        q = self.posterior(x)
        boxes, pres = self.sample(q)
        fg, bg = self.reconstruction_terms(x, masks, boxes, pres, background=step >= bg_start)
        zero = x.new_zeros(())
        q_pres = torch.sigmoid(q["pres_logit"]).clamp(1e-6, 1 - 1e-6)
        p0 = cfg.pres_prior
        kl_pres = q_pres * (q_pres / p0).log() + (1 - q_pres) * ((1 - q_pres) / (1 - p0)).log()
        kl_gauss = sum(0.5 * (q[m] ** 2 + q[s] ** 2 - 1.0) - q[s].log()
                       for m, s in (("pos_mean", "pos_std"), ("dim_mean", "dim_std")))
        kl = kl_pres.sum(1) + kl_gauss.sum((1, 2))
        loss = fg + bg + kl
        pc = zero
        if pc_start is not None and step >= pc_start:
            pc = cfg.pc_weight * self._pc_loss(x, masks, background)
            loss = loss + pc
        loss = loss.mean()
        return {"loss": loss, "fg": fg.mean().detach(), "bg": bg.mean().detach() if bg.dim() else bg,
                "kl": kl.mean().detach(), "pc": pc.detach() if pc.dim() == 0 else pc.mean().detach()}

    def reconstruction_terms(self, x: torch.Tensor, masks: torch.Tensor, boxes: torch.Tensor, pres: torch.Tensor,
                             *, background: bool = True) -> tuple[torch.Tensor, torch.Tensor]:
        """Eq. 7's fg and (weighted) bg negative log-likelihoods per image for given boxes and presence.

        Args:
            x: float images ``[B, 3, H, W]``; masks: MONet masks ``[B, K + 1, H, W]``;
            boxes: ``[B, K, 4]``; pres: ``[B, K]`` (sampled in training, deterministic to probe the loss).

        Keyword Args:
            background (bool): compute the bg term; else it is a zero scalar. Defaults to True.

        Returns:
            ``fg`` ``[B]`` and ``bg`` (``[B]``, or a zero scalar), as summed in :meth:`loss`.
        """
        cfg = self.cfg
        b, k, hgt, wid = x.shape[0], cfg.slots, x.shape[2], x.shape[3]
        flat = boxes.reshape(b * k, 4)
        target = (x.unsqueeze(1) * masks[:, 1:].unsqueeze(2)).reshape(b * k, 3, hgt, wid)   # masked images
        recon = paste(crop(target, flat, cfg.glimpse), flat, hgt, wid) * pres.reshape(b * k, 1, 1, 1)
        c = -math.log(cfg.sigma) - 0.5 * math.log(2 * math.pi)
        fg = -(-0.5 * ((target - recon) / cfg.sigma) ** 2 + c).reshape(b, -1).sum(1)
        bg = x.new_zeros(())
        if background:
            ind = paste(x.new_ones(b * k, 1, cfg.glimpse, cfg.glimpse), flat, hgt, wid)
            free = (1.0 - pres.reshape(b, k, 1, 1) * ind.reshape(b, k, hgt, wid)).prod(1)           # [B, H, W]
            bg = -cfg.bg_weight * (-0.5 * ((masks[:, 0] - free) / cfg.sigma) ** 2 + c).reshape(b, -1).sum(1)
        return fg, bg

    def _pc_loss(self, x: torch.Tensor, masks: torch.Tensor, background: torch.Tensor | None) -> torch.Tensor:
        cfg = self.cfg
        b, k, hgt, wid = x.shape[0], cfg.slots, x.shape[2], x.shape[3]
        with torch.no_grad():
            boxes, pres = self.encode(x)
            i = int(torch.randint(k, ()))
            m_i = masks[:, 1 + i:2 + i]                                                     # [B, 1, H, W]
            if background is None:
                w = masks[:, :1]
                background = (x * w).sum((0, 2, 3)) / w.sum((0, 2, 3)).clamp_min(1e-6)
            bgc = background.view(1, 3, 1, 1).to(x)
            old = boxes[:, i]
            new = torch.cat([torch.rand(b, 2, device=x.device) * 2 - 1,
                             (old[:, 2:] + (torch.rand(b, 2, device=x.device) * 2 - 1) * cfg.pc_jitter).clamp(0, 1)],
                            -1)
            obj = paste(crop(torch.cat([x * m_i, m_i], 1), old, cfg.glimpse), new, hgt, wid)
            others = (masks[:, 1:].sum(1, keepdim=True) - m_i).clamp(0, 1)
            alpha = obj[:, 3:] * (1 - others)
            scene = x * (1 - m_i) + bgc * m_i
            edited = (scene * (1 - alpha) + obj[:, :3] * (1 - others)).clamp(0, 1)
            keep = torch.ones(k, device=x.device)
            keep[i] = 0.0
            before = torch.cat([boxes, pres.unsqueeze(-1)], -1)
        e_boxes, e_pres = self.encode(edited)
        after = torch.cat([e_boxes, e_pres.unsqueeze(-1)], -1)
        return (((after - before) ** 2) * keep.view(1, k, 1)).sum((1, 2)) / (5 * (k - 1))


def load_bbox_encoder(path, map_location: str | torch.device = "cpu") -> BboxEncoder:
    """Load a BboxEncoder saved by ``recipes/train_bbox_encoder.py`` (``{"config", "model"}``), in eval mode.

    Args:
        path: the ``.pt`` file.
        map_location: torch device. Defaults to ``"cpu"``.

    Raises:
        FileNotFoundError: no such file.
        ValueError: the file is not a readable BboxEncoder checkpoint.
    """
    from bbhgg.perception._io import load_model

    return load_model(path, "BboxEncoder", BboxEncoder, BboxEncoderConfig, map_location)
