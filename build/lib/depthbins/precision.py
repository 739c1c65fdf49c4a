"""Float32 islands under mixed precision.

With ``trainer.precision=bf16-mixed`` (or ``16-mixed``) the encoders and decoders run their
convolutions in half precision under autocast. What follows them must not: a bf16 soft-argmax over
128 bins quantises the disparity (bf16 keeps 8 significant bits, so neighbouring bins of 1/128
merge), a bf16 sigmoid, depth conversion, warp or SSIM loses the photometric signal, and bf16 pose
parameters make jittery rotations. :func:`float32_region` disables autocast and casts its floating
arguments to float32; it wraps

- every discretisation head (continuous sigmoid, probability estimator, bins generator, soft-argmax);
- the pose parameters → 4×4 transforms;
- the whole objective (warping, SSIM, L1, minimum reprojection, smoothness, uniformizing).

Without autocast the decorator costs nothing (no cast, no context).
"""

from __future__ import annotations

import functools
from collections.abc import Callable

import torch
from torch import Tensor


def _autocast_on(device_type: str) -> bool:
    try:
        return torch.is_autocast_enabled(device_type)
    except TypeError:  # torch < 2.4
        return torch.is_autocast_enabled() if device_type == "cuda" else torch.is_autocast_cpu_enabled()


def _to_float32(value):
    if isinstance(value, Tensor) and value.is_floating_point() and value.dtype != torch.float32:
        return value.float()
    if isinstance(value, (list, tuple)):
        return type(value)(_to_float32(v) for v in value)
    if isinstance(value, dict):
        return {k: _to_float32(v) for k, v in value.items()}
    return value


def _device_type(args, kwargs) -> str | None:
    for value in list(args) + list(kwargs.values()):
        if isinstance(value, Tensor):
            return value.device.type
        if isinstance(value, (list, tuple)) and value and isinstance(value[0], Tensor):
            return value[0].device.type
        if isinstance(value, dict):
            for v in value.values():
                if isinstance(v, Tensor):
                    return v.device.type
                inner = getattr(v, "disp", None)
                if isinstance(inner, Tensor):
                    return inner.device.type
    return None


def float32_region(fn: Callable) -> Callable:
    """Run ``fn`` with autocast off and its floating tensor arguments (also inside lists, tuples,
    dicts) in float32 — when autocast is on; otherwise call it as it is."""

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        device = _device_type(args, kwargs)
        if device is None or not _autocast_on(device):
            return fn(*args, **kwargs)
        with torch.autocast(device_type=device, enabled=False):
            return fn(*_to_float32(args), **_to_float32(kwargs))

    return wrapper
