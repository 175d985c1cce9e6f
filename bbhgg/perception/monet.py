"""MONet (Burgess et al. 2019; paper Sec. III-A, eq. 1): an attention U-Net and a component VAE over K + 1 slots.

The attention network splits the image into ``K + 1 = 6`` soft masks by recursive stick breaking: at step
``k`` it reads the image and the remaining *scope* ``s_k`` and outputs ``alpha_k``; ``m_k = s_k alpha_k``,
``s_{k+1} = s_k (1 - alpha_k)``, and the last slot takes the final scope. Slot 0 is the background
(``sigma_bg = 0.09``), slots 1..K the foreground (``sigma_fg = 0.11``). The component VAE encodes each
``(image, m_k)`` into a latent ``z_k`` and decodes an RGB image and a mask logit per slot (spatial broadcast
decoder). The loss, per image::

    recon + beta * sum_k KL(q(z_k | x, m_k) || N(0, I))      (beta = 8)
          + gamma * sum_pix KL(m || softmax_k(mask logits))  (gamma = 5)

with ``recon`` either ``-sum_pix sum_k m_k log N(x; mu_k, sigma_k)`` (``recon="weighted"``, the default: the
authors' code, reference §6.2, and the public implementation they built on) or eq. 1 as the paper writes it,
``-sum_pix log sum_k m_k N(x; mu_k, sigma_k)`` (``recon="mixture"``). The weighted form is the one trained here:
under the mixture a soft mask costs only ``-log m_k`` per pixel, and a mixture run of this size collapsed
(slot 0 took 86 % of every image, held-out foreground ARI 0.14 after 1 500 steps), while the weighted form
charges every slot's share of a pixel its full reconstruction error, which drives the masks to a hard split.

**Size chosen, and why.** The authors' attention U-Net has 5 levels of 64..1024 channels (one conv-BN-ReLU per
level) and a full-resolution 32-channel decoder: several GFLOP per image (the U-Net runs K times per image), far
beyond one CPU thread in half an hour. This module keeps the authors' *structure* (one conv3x3-norm-ReLU per level,
2x2 max-pool down, 2x2 transposed conv up with skip concatenation, a 1x1 conv to 2 logits; encoder of 3 stride-2
valid convs + one hidden FC layer; broadcast decoder of two 3x3 valid convs + 1x1; latent 6) and shrinks it,
:data:`SMALL`:

* attention U-Net ``(16, 32, 32, 64)`` channels over 4 levels, run on a ``pixel_unshuffle``-d 32 x 32 input
  (4 x 4 = 16 input channels) and ``pixel_shuffle``-d back to full-resolution 64 x 64 logits, so the masks keep
  every pixel while the convs run at a quarter of the pixels (``attention_stride=2``);
* component VAE at half resolution (``vae_stride=2``): encoder ``(32, 32, 64)`` + FC 128 on the 2x average-
  pooled image and mask, decoder of 16 channels at 32 x 32, upsampled bilinearly.

Measured on this 2-core machine, one thread, beside two other jobs: the authors' layout at full resolution, even
narrowed to 16..64 channels, trained at ~13-22 img/s; :data:`SMALL` at 50-58 img/s: 5 500 steps of 16 images
(88 000 images, 2.4 passes of the training part) took 29 minutes and reached a held-out foreground ARI of 0.79. The scenes are flat-coloured objects on a flat background, each object in a distinct
colour, which a narrow network separates; the figures reached are in ``docs/perception.md``. :data:`AUTHORS`
holds the original sizes for a machine that can afford them.

Other deliberate differences from the authors' code: scopes and masks are computed in log space (numerically
safer); the U-Net normalises with affine instance norm (as the public MONet implementation the authors built
on), which behaves the same in training and eval mode, where BatchNorm's running statistics would average over
the K differently-scoped passes (``norm="batch"`` gives the authors' choice); the optimiser is the recipe's
choice (``recipes/train_monet.py``).
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import torch
import torch.nn.functional as F
from torch import nn

__all__ = ["MONetConfig", "MONet", "AttentionUNet", "ComponentVAE", "SMALL", "AUTHORS", "images_to_float"]


@dataclass(frozen=True)
class MONetConfig:
    """Sizes and loss weights of :class:`MONet`.

    Attributes:
        slots: ``K + 1`` (slot 0 is the background).
        attention_channels: channels of the U-Net levels (one conv per level, ``len`` levels).
        encoder_channels: channels of the VAE encoder's three stride-2 convs.
        encoder_hidden: width of the VAE encoder's hidden FC layer.
        decoder_channels: channels of the broadcast decoder's two 3x3 convs.
        attention_stride: the U-Net works on ``pixel_unshuffle``-d inputs of ``image_size / attention_stride`` and
            its logits are ``pixel_shuffle``-d back, so the masks keep the full resolution (1: the authors' net).
        norm: normalisation in the U-Net's conv blocks: ``"instance"`` (affine instance norm, as the reference
            implementation the authors built on; the same in training and eval mode) or ``"batch"`` (the authors).
        vae_stride: the component VAE works at ``image_size / vae_stride``: its encoder reads the image and mask
            average-pooled by this factor and its decoder's output is upsampled bilinearly (1: the authors'
            full resolution).
        latent: size of each slot's latent.
        beta: KL weight of the latents (eq. 1).
        gamma: KL weight of the mask reconstruction (eq. 1).
        sigma_bg: likelihood std of the background slot.
        sigma_fg: likelihood std of the foreground slots.
        recon: ``"weighted"`` (the authors' code, the default) or ``"mixture"`` (eq. 1 as written).
        image_size: height and width of the images.
    """

    slots: int = 6
    attention_channels: tuple[int, ...] = (16, 32, 32, 64)
    encoder_channels: tuple[int, int, int] = (32, 32, 64)
    encoder_hidden: int = 128
    decoder_channels: int = 16
    latent: int = 6
    beta: float = 8.0
    gamma: float = 5.0
    sigma_bg: float = 0.09
    sigma_fg: float = 0.11
    recon: str = "weighted"
    image_size: int = 64
    vae_stride: int = 2
    attention_stride: int = 2
    norm: str = "instance"

    def __post_init__(self) -> None:
        if self.slots < 2:
            raise ValueError(f"slots must be at least 2 (background + one object), got {self.slots}")
        if self.norm not in ("instance", "batch"):
            raise ValueError(f"norm must be 'instance' or 'batch', got {self.norm!r}")
        if self.recon not in ("mixture", "weighted"):
            raise ValueError(f"recon must be 'mixture' or 'weighted', got {self.recon!r}")
        if self.attention_stride < 1 or self.image_size % (self.attention_stride * 2 ** (len(self.attention_channels) - 1)):
            raise ValueError(f"image_size {self.image_size} must be divisible by 2^(levels-1) = "
                             f"{2 ** (len(self.attention_channels) - 1)}")
        if self.vae_stride < 1 or self.image_size % self.vae_stride:
            raise ValueError(f"vae_stride must divide image_size, got {self.vae_stride}")
        if self._encoder_out() < 1:
            raise ValueError(f"image_size {self.image_size} is too small for three stride-2 valid convs")

    def _encoder_out(self) -> int:
        s = self.image_size // self.vae_stride
        for _ in range(3):
            s = (s - 3) // 2 + 1
        return s

    def to_dict(self) -> dict:
        d = asdict(self)
        d["attention_channels"] = list(self.attention_channels)
        d["encoder_channels"] = list(self.encoder_channels)
        return d

    @classmethod
    def from_dict(cls, d: dict) -> MONetConfig:
        d = dict(d)
        d["attention_channels"] = tuple(d["attention_channels"])
        d["encoder_channels"] = tuple(d["encoder_channels"])
        return cls(**d)


#: The size trained in this repo (see the module docstring).
SMALL = MONetConfig()
#: The authors' sizes (U-Net 64..1024 over 5 levels, encoder 32/64/64 + FC 256, decoder 32).
AUTHORS = MONetConfig(attention_channels=(64, 128, 256, 512, 1024), encoder_channels=(32, 64, 64),
                      encoder_hidden=256, decoder_channels=32, vae_stride=1, attention_stride=1, norm="batch")


def images_to_float(images: torch.Tensor) -> torch.Tensor:
    """``uint8 [B, H, W, 3]`` (or float channels-last in [0, 1]) -> ``float32 [B, 3, H, W]`` in [0, 1]."""
    x = images.permute(0, 3, 1, 2)
    if x.dtype == torch.uint8:
        return x.float().div_(255.0)
    return x.float()


def _conv_bn_relu(cin: int, cout: int, norm: str = "instance") -> nn.Sequential:
    layer = nn.InstanceNorm2d(cout, affine=True) if norm == "instance" else nn.BatchNorm2d(cout)
    return nn.Sequential(nn.Conv2d(cin, cout, 3, padding=1, bias=False), layer, nn.ReLU(inplace=True))


class AttentionUNet(nn.Module):
    """The attention network: ``(image, log scope) -> (log alpha, log (1 - alpha))``, U-Net with one conv per level.

    Args:
        channels: channels per level, top (full resolution) first.

    Examples:
        >>> net = AttentionUNet((8, 16))
        >>> la, l1a = net(torch.rand(2, 3, 16, 16), torch.zeros(2, 1, 16, 16))
        >>> la.shape, bool(torch.allclose(la.exp() + l1a.exp(), torch.ones(1)))
        (torch.Size([2, 1, 16, 16]), True)
    """

    def __init__(self, channels: tuple[int, ...] = (16, 32, 32, 64), stride: int = 1, norm: str = "instance") -> None:
        super().__init__()
        chans = list(channels)
        self.stride = int(stride)
        cin = 4 * self.stride ** 2
        self.down = nn.ModuleList([_conv_bn_relu(cin if i == 0 else chans[i - 1], c, norm) for i, c in enumerate(chans)])
        self.up = nn.ModuleList([nn.ConvTranspose2d(chans[i + 1], chans[i], 2, stride=2)
                                 for i in range(len(chans) - 1)])
        self.merge = nn.ModuleList([_conv_bn_relu(2 * chans[i], chans[i], norm) for i in range(len(chans) - 1)])
        self.head = nn.Conv2d(chans[0], 2 * self.stride ** 2, 1)

    def forward(self, x: torch.Tensor, log_scope: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        h = torch.cat([x, log_scope], dim=1)
        if self.stride > 1:
            h = F.pixel_unshuffle(h, self.stride)
        skips = []
        for i, block in enumerate(self.down):
            if i:
                h = F.max_pool2d(h, 2)
            h = block(h)
            skips.append(h)
        for i in reversed(range(len(self.up))):
            h = self.merge[i](torch.cat([self.up[i](h), skips[i]], dim=1))
        logits = self.head(h)
        if self.stride > 1:
            logits = F.pixel_shuffle(logits, self.stride)
        logp = F.log_softmax(logits, dim=1)
        return logp[:, :1], logp[:, 1:]


class ComponentVAE(nn.Module):
    """The component VAE: ``(image, mask) -> z`` and ``z -> (RGB mean, mask logit)`` (spatial broadcast decoder).

    Args:
        cfg: sizes.

    Examples:
        >>> vae = ComponentVAE(MONetConfig(image_size=32, attention_channels=(8, 16)))
        >>> mu, logvar = vae.encode(torch.rand(3, 3, 32, 32), torch.rand(3, 1, 32, 32))
        >>> rgb, logit = vae.decode(mu)
        >>> mu.shape, rgb.shape, logit.shape
        (torch.Size([3, 6]), torch.Size([3, 3, 32, 32]), torch.Size([3, 1, 32, 32]))
    """

    def __init__(self, cfg: MONetConfig = SMALL) -> None:
        super().__init__()
        c1, c2, c3 = cfg.encoder_channels
        self.encoder = nn.Sequential(
            nn.Conv2d(4, c1, 3, stride=2), nn.ReLU(inplace=True),
            nn.Conv2d(c1, c2, 3, stride=2), nn.ReLU(inplace=True),
            nn.Conv2d(c2, c3, 3, stride=2), nn.ReLU(inplace=True),
            nn.Flatten(),
            nn.Linear(c3 * cfg._encoder_out() ** 2, cfg.encoder_hidden), nn.ReLU(inplace=True),
            nn.Linear(cfg.encoder_hidden, 2 * cfg.latent),
        )
        d = cfg.decoder_channels
        self.decoder = nn.Sequential(
            nn.Conv2d(cfg.latent + 2, d, 3), nn.ReLU(inplace=True),
            nn.Conv2d(d, d, 3), nn.ReLU(inplace=True),
            nn.Conv2d(d, 4, 1),
        )
        s = cfg.image_size // cfg.vae_stride + 4
        self.out_size = cfg.image_size
        self.stride = cfg.vae_stride
        lin = torch.linspace(-1.0, 1.0, s)
        yy, xx = torch.meshgrid(lin, lin, indexing="ij")
        self.register_buffer("coords", torch.stack([xx, yy])[None], persistent=False)
        self.latent = cfg.latent

    def encode(self, x: torch.Tensor, mask: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        h = torch.cat([x, mask], dim=1)
        if self.stride > 1:
            h = F.avg_pool2d(h, self.stride)
        mu, logvar = self.encoder(h).chunk(2, dim=1)
        return mu, logvar

    def decode(self, z: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        n, s = z.shape[0], self.coords.shape[-1]
        h = torch.cat([z[:, :, None, None].expand(n, self.latent, s, s), self.coords.expand(n, 2, s, s)], dim=1)
        out = self.decoder(h)
        if out.shape[-1] != self.out_size:
            out = F.interpolate(out, size=(self.out_size, self.out_size), mode="bilinear", align_corners=False)
        return torch.sigmoid(out[:, :3]), out[:, 3:]


class MONet(nn.Module):
    """MONet with ``cfg.slots`` slots (slot 0 background): :meth:`masks` for inference, :meth:`loss` for training.

    Args:
        cfg: sizes and loss weights. Defaults to :data:`SMALL`.

    Examples:
        >>> torch.manual_seed(0)  # doctest: +ELLIPSIS
        <torch._C.Generator object at ...>
        >>> net = MONet(MONetConfig(image_size=32, attention_channels=(8, 16)))
        >>> x = torch.rand(4, 3, 32, 32)
        >>> m = net.masks(x)
        >>> m.shape, bool(torch.allclose(m.sum(1), torch.ones(4, 32, 32), atol=1e-5))
        (torch.Size([4, 6, 32, 32]), True)
        >>> out = net.loss(x)
        >>> sorted(out)[:3], bool(out["loss"].isfinite())
        (['kl_latent', 'kl_mask', 'log_masks'], True)
    """

    def __init__(self, cfg: MONetConfig = SMALL) -> None:
        super().__init__()
        self.cfg = cfg
        self.attention = AttentionUNet(cfg.attention_channels, cfg.attention_stride, cfg.norm)
        self.vae = ComponentVAE(cfg)
        sig = torch.full((cfg.slots,), cfg.sigma_fg)
        sig[0] = cfg.sigma_bg
        self.register_buffer("sigma", sig, persistent=False)

    def _check(self, x: torch.Tensor) -> None:
        s = self.cfg.image_size
        if x.dim() != 4 or x.shape[1] != 3 or x.shape[2] != s or x.shape[3] != s or not x.is_floating_point():
            raise ValueError(f"MONet expects float images [B, 3, {s}, {s}] in [0, 1], got {x.dtype} "
                             f"{tuple(x.shape)}")

    def log_masks(self, x: torch.Tensor) -> torch.Tensor:
        """``[B, slots, H, W]`` log masks by stick breaking (they sum to 1 over slots)."""
        self._check(x)
        log_scope = torch.zeros_like(x[:, :1])
        out = []
        for _ in range(self.cfg.slots - 1):
            la, l1a = self.attention(x, log_scope)
            out.append(log_scope + la)
            log_scope = log_scope + l1a
        out.append(log_scope)
        return torch.cat(out, dim=1)

    @torch.no_grad()
    def masks(self, x: torch.Tensor) -> torch.Tensor:
        """``[B, slots, H, W]`` masks of float images ``[B, 3, H, W]`` in [0, 1] (no gradient)."""
        return self.log_masks(x).exp()

    def loss(self, x: torch.Tensor) -> dict[str, torch.Tensor]:
        """Eq. 1, averaged over the batch: ``loss``, its terms ``nll``, ``kl_latent``, ``kl_mask``, and ``log_masks``."""
        cfg = self.cfg
        b, k = x.shape[0], cfg.slots
        log_m = self.log_masks(x)                                          # [B, K, H, W]
        xs = x.unsqueeze(1).expand(b, k, *x.shape[1:]).reshape(b * k, *x.shape[1:])
        mu, logvar = self.vae.encode(xs, log_m.reshape(b * k, 1, *x.shape[2:]).exp())
        z = mu + torch.randn_like(mu) * (0.5 * logvar).exp()
        rgb, logit = self.vae.decode(z)
        rgb = rgb.reshape(b, k, 3, *x.shape[2:])
        logit = logit.reshape(b, k, *x.shape[2:])
        sigma = self.sigma.view(1, k, 1, 1, 1)
        log_px = (-0.5 * ((x.unsqueeze(1) - rgb) / sigma) ** 2 - sigma.log() - 0.5 * math.log(2 * math.pi)).sum(2)
        if cfg.recon == "mixture":
            nll = -torch.logsumexp(log_m + log_px, dim=1).sum((1, 2))
        else:
            nll = -(log_m.exp() * log_px).sum((1, 2, 3))
        kl_latent = (0.5 * (mu ** 2 + logvar.exp() - 1.0 - logvar)).sum(1).reshape(b, k).sum(1)
        log_mhat = F.log_softmax(logit, dim=1)
        kl_mask = (log_m.exp() * (log_m - log_mhat)).sum((1, 2, 3))
        loss = nll + cfg.beta * kl_latent + cfg.gamma * kl_mask
        return {"loss": loss.mean(), "nll": nll.mean().detach(), "kl_latent": kl_latent.mean().detach(),
                "kl_mask": kl_mask.mean().detach(), "log_masks": log_m.detach()}


def load_monet(path, map_location: str | torch.device = "cpu") -> MONet:
    """Load a MONet saved by ``recipes/train_monet.py`` (``{"config": ..., "model": state_dict}``), in eval mode.

    Args:
        path: the ``.pt`` file.
        map_location: torch device. Defaults to ``"cpu"``.

    Raises:
        FileNotFoundError: no such file.
        ValueError: the file is not a readable MONet checkpoint.
    """
    from bbhgg.perception._io import load_model

    return load_model(path, "MONet", MONet, MONetConfig, map_location)


__all__.append("load_monet")
