"""Reduced precision only where the CPU computes it natively.

bfloat16 pays on CPUs with native bf16 arithmetic (x86 AVX512-BF16 or AMX-BF16, ARM's BF16 extension): there
oneDNN's bf16 matrix kernels run about twice as fast as fp32. Elsewhere (an AVX2 host, say) torch emulates
bf16 by converting to and from fp32 around every kernel, which made HGG's value term about 4x *slower*. So
:func:`fast_dtype` returns ``torch.bfloat16`` only on such CPUs and ``torch.float32`` everywhere else.

The decision reads torch's own view of the CPU: the vector width ATen dispatches to
(``torch.backends.cpu.get_cpu_capability()``: ``"AVX512"`` on an x86 CPU whose bf16 kernels torch uses) and
the feature flags ``torch.cpu.get_capabilities()`` reports (cpuinfo's, the same as ``/proc/cpuinfo``'s
``avx512_bf16`` / ``amx_bf16`` on Linux; ``/proc/cpuinfo`` is read where torch has no such mapping). The
environment variable ``BBHGG_FAST_DTYPE`` (``bfloat16`` or ``float32``) overrides the choice.

:func:`resolve_precision` turns a config's ``precision`` (``"float32"``, ``"bfloat16"`` or ``"auto"``) into the
dtype a computation runs in, and :func:`autocast` gives the matching context (torch's autocast for bfloat16,
nothing at all for float32, so a float32 computation is exactly the one written without it).
"""
from __future__ import annotations

import contextlib
import os
import platform

import torch

__all__ = ["PRECISIONS", "autocast", "cpu_features", "fast_dtype", "native_bf16", "resolve_precision"]

#: A config's ``precision`` values (:func:`resolve_precision`).
PRECISIONS = ("float32", "bfloat16", "auto")

_X86_BF16 = ("avx512_bf16", "amx_bf16")
_ARM_BF16 = ("bf16", "sve_bf16")
_OVERRIDE = "BBHGG_FAST_DTYPE"


def cpu_features() -> dict:
    """The CPU's feature flags as ``{name: bool}`` (``torch.cpu.get_capabilities()``, else ``/proc/cpuinfo``)."""
    get = getattr(torch.cpu, "get_capabilities", None)
    if get is not None:
        return {k: v for k, v in dict(get()).items() if isinstance(v, bool)}
    flags: set[str] = set()
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                key = line.split(":", 1)[0].strip().lower()
                if key in ("flags", "features"):
                    flags.update(line.split(":", 1)[1].split())
    except OSError:
        pass
    return {name: True for name in flags}


def native_bf16() -> bool:
    """Whether this CPU computes bfloat16 natively (and torch dispatches to kernels that use it).

    x86: torch's capability is ``"AVX512"`` (or wider) and the CPU has AVX512-BF16 or AMX-BF16. ARM: the CPU has
    the BF16 extension.

    Examples:
        >>> isinstance(native_bf16(), bool)
        True
    """
    features = cpu_features()
    machine = platform.machine().lower()
    if machine in ("x86_64", "amd64", "i386", "i686"):
        capability = torch.backends.cpu.get_cpu_capability()
        return capability.startswith("AVX512") and any(features.get(f, False) for f in _X86_BF16)
    if machine in ("aarch64", "arm64"):
        return any(features.get(f, False) for f in _ARM_BF16)
    return False


def fast_dtype() -> torch.dtype:
    """``torch.bfloat16`` where the CPU has native bf16 (:func:`native_bf16`), else ``torch.float32``.

    ``BBHGG_FAST_DTYPE=bfloat16`` or ``=float32`` in the environment overrides the choice.

    Examples:
        >>> fast_dtype() in (torch.float32, torch.bfloat16)
        True
        >>> import os
        >>> os.environ["BBHGG_FAST_DTYPE"] = "float32"
        >>> fast_dtype()
        torch.float32
        >>> del os.environ["BBHGG_FAST_DTYPE"]
    """
    forced = os.environ.get(_OVERRIDE, "").strip().lower()
    if forced:
        if forced in ("bfloat16", "bf16"):
            return torch.bfloat16
        if forced in ("float32", "fp32"):
            return torch.float32
        raise ValueError(f"{_OVERRIDE}={forced!r}: expected 'bfloat16' or 'float32'")
    return torch.bfloat16 if native_bf16() else torch.float32


def resolve_precision(precision: str, device: torch.device | str = "cpu") -> torch.dtype:
    """The dtype of a computation whose config says ``precision``, on ``device``.

    ``"float32"`` and ``"bfloat16"`` are taken as they are; ``"auto"`` is :func:`fast_dtype` on the CPU (bfloat16
    only where the CPU computes it natively) and float32 on any other device.

    Raises:
        ValueError: ``precision`` is none of :data:`PRECISIONS`.

    Examples:
        >>> resolve_precision("float32"), resolve_precision("bfloat16", "cuda")
        (torch.float32, torch.bfloat16)
        >>> resolve_precision("auto", "cuda")
        torch.float32
        >>> resolve_precision("fp16")
        Traceback (most recent call last):
        ...
        ValueError: precision must be one of float32, bfloat16, auto; got 'fp16'
    """
    if precision not in PRECISIONS:
        raise ValueError(f"precision must be one of {', '.join(PRECISIONS)}; got {precision!r}")
    if precision == "auto":
        return fast_dtype() if torch.device(device).type == "cpu" else torch.float32
    return torch.bfloat16 if precision == "bfloat16" else torch.float32


def autocast(dtype: torch.dtype, device: torch.device | str = "cpu"):
    """The context a computation of ``dtype`` runs in: torch's autocast to bfloat16 on ``device``'s type, or, for
    float32, a context that does nothing (the computation is the plain float32 one, bit for bit).

    Examples:
        >>> with autocast(torch.bfloat16):
        ...     (torch.ones(2, 2) @ torch.ones(2, 2)).dtype
        torch.bfloat16
        >>> with autocast(torch.float32):
        ...     (torch.ones(2, 2) @ torch.ones(2, 2)).dtype
        torch.float32
    """
    if dtype == torch.float32:
        return contextlib.nullcontext()
    if dtype != torch.bfloat16:
        raise ValueError(f"autocast: float32 or bfloat16, not {dtype}")
    return torch.autocast(torch.device(device).type, dtype=torch.bfloat16)
