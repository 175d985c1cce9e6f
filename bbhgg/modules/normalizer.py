"""HER-style input normalisation: running mean/std over all data ever seen, std floor, clip."""
from __future__ import annotations

from collections.abc import Sequence

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from tensordict.utils import NestedKey
from torch import nn

__all__ = ["RunningNorm", "InputNormalizer"]


class RunningNorm(nn.Module):
    """``clip((x - mean) / max(std, std_floor), -clip, clip)`` with cumulative (never decaying) statistics.

    The statistics are buffers (in the ``state_dict``) and change only through :meth:`update`, so stored
    transitions stay raw and are normalised with the current statistics when sampled, as off-policy HER needs.

    Args:
        size (int): input width.

    Keyword Args:
        std_floor (float): smallest std. Defaults to 0.01.
        clip (float): output clip. Defaults to 5.

    Examples:
        >>> norm = RunningNorm(2)
        >>> norm.update(torch.tensor([[0.0, 10.0], [2.0, 10.0]]))
        >>> norm(torch.tensor([[1.0, 10.0], [3.0, 11.0]]))
        tensor([[0., 0.],
                [2., 5.]])
    """

    def __init__(self, size: int, *, std_floor: float = 0.01, clip: float = 5.0) -> None:
        super().__init__()
        self.size, self.std_floor, self.clip = int(size), float(std_floor), float(clip)
        self.register_buffer("sum", torch.zeros(size, dtype=torch.float64))
        self.register_buffer("sumsq", torch.zeros(size, dtype=torch.float64))
        self.register_buffer("count", torch.zeros((), dtype=torch.float64))
        self.register_buffer("mean", torch.zeros(size))
        self.register_buffer("std", torch.ones(size))

    @torch.no_grad()
    def update(self, x: torch.Tensor) -> None:
        x = x.reshape(-1, self.size).to(torch.float64)
        self.sum += x.sum(0)
        self.sumsq += x.pow(2).sum(0)
        self.count += x.shape[0]
        mean = self.sum / self.count
        var = (self.sumsq / self.count - mean.pow(2)).clamp_min(0.0)
        self.mean.copy_(mean)
        self.std.copy_(var.sqrt().clamp_min(self.std_floor))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return ((x - self.mean) / self.std).clamp(-self.clip, self.clip)


class InputNormalizer(TensorDictModuleBase):
    """Concatenates ``in_keys`` (observation, goal, features) and normalises them into ``out_key``.

    One instance is shared by the actor, the critic, the target networks and HGG's value estimate, as one
    normaliser per input vector is in the original; it is outside the networks so that soft target updates
    never average its statistics.

    Args:
        in_keys: keys concatenated along the last dim, in this order.
        sizes: their widths.

    Keyword Args:
        out_key (NestedKey): where the normalised input goes. Defaults to ``"policy_input"``.
        std_floor (float): Defaults to 0.01.
        clip (float): Defaults to 5.

    Examples:
        >>> from tensordict import TensorDict
        >>> n = InputNormalizer(["observation", "desired_goal"], [4, 3])
        >>> td = TensorDict({"observation": torch.randn(8, 4), "desired_goal": torch.randn(8, 3)}, [8])
        >>> n.update(td)
        >>> n(td)["policy_input"].shape
        torch.Size([8, 7])
    """

    def __init__(self, in_keys: Sequence[NestedKey], sizes: Sequence[int], *, out_key: NestedKey = "policy_input",
                 std_floor: float = 0.01, clip: float = 5.0) -> None:
        super().__init__()
        if len(in_keys) != len(sizes):
            raise ValueError("in_keys and sizes must have the same length")
        self.in_keys = list(in_keys)
        self.out_keys = [out_key]
        self.sizes = [int(s) for s in sizes]
        self.norm = RunningNorm(sum(self.sizes), std_floor=std_floor, clip=clip)

    @property
    def size(self) -> int:
        return self.norm.size

    def cat(self, td: TensorDictBase, prefix: tuple = ()) -> torch.Tensor:
        """The raw concatenated input of ``td`` (or of ``td[prefix]``, e.g. ``("next",)``)."""
        return torch.cat([td[prefix + (k,) if isinstance(k, str) else prefix + tuple(k)] for k in self.in_keys], -1)

    def normalize(self, td: TensorDictBase, prefix: tuple = ()) -> torch.Tensor:
        return self.norm(self.cat(td, prefix))

    def update(self, td: TensorDictBase, prefix: tuple = ()) -> None:
        self.norm.update(self.cat(td, prefix))

    def forward(self, td: TensorDictBase) -> TensorDictBase:
        td.set(self.out_keys[0], self.normalize(td))
        return td
