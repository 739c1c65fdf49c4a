"""Uniformizing loss (paper Eqs. 7–9): balance the valid samples across the bins.

Two variants:

- ``"ii"`` (the paper's choice, Eq. 8 — default): ``P_avgⁿ`` is the mean probability of bin n over
  the valid pixels, ``L = Σₙ ‖P_avgⁿ − 1/N‖``. Differentiable.
- ``"i"`` (Eq. 7, the paper's naive ablation): ``cₙ / c_valid`` counts the valid pixels whose
  argmax is n. **argmax passes no gradient**, so this variant never changes the weights; it is kept as
  the paper's ablation and as a monitor (it is logged whichever variant is trained).

"Valid" pixels (Eq. 9, ``L_u = 𝓜(L_u^{ii)})``) are those auto-masking keeps, i.e. where a reprojection
beat the identity error at the same scale. The mask lives at the loss resolution; for a volume at a
coarser decoder scale it is average-pooled to per-pixel *weights* (the fraction of valid pixels under
each coarse pixel) — exactly the masked mean of the volume upsampled with nearest neighbours.

The paper writes ‖·‖ and calls it "the L2 norm". Applied to the scalar ``P_avgⁿ − 1/N`` that is
``|·|``: ``norm="abs"`` is that literal reading and the default. ``norm="squared"`` sums squares;
``norm="l2"`` reads it as the Euclidean norm of the whole N-vector; ``norm="smooth_abs"`` is ``|·|``
rounded off within ``delta`` of 0 (Huber: ``x²/(2δ) + δ/2`` there, default ``δ = 1/N``), so that a
near-uniform volume is not held in place by a constant force (``docs/uniformizing.md``).

Scope: the bins of ADDV are per image, so the average is taken per image and the loss is averaged
over the images that have valid pixels (``scope="image"``, default); ``scope="batch"`` pools the valid
pixels of the whole batch first.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import Tensor

VARIANTS = ("i", "ii")
NORMS = ("abs", "squared", "l2", "smooth_abs")
SCOPES = ("image", "batch")


def mask_to_weights(valid: Tensor, size: tuple[int, int]) -> Tensor:
    """Valid mask ``(B, H, W)`` → weights ``(B, 1, h, w)``: fraction of valid pixels per coarse pixel."""
    weights = valid.unsqueeze(1).to(torch.get_default_dtype() if not valid.is_floating_point() else valid.dtype)
    if weights.shape[-2:] == tuple(size):
        return weights
    H, W = weights.shape[-2:]
    h, w = size
    if H % h or W % w or H // h != W // w:
        raise ValueError(f"mask {H}x{W} is not an integer multiple of the volume {h}x{w}")
    return F.avg_pool2d(weights, H // h)


def bin_occupancy(prob: Tensor | None, weights: Tensor | None = None, scope: str = "image", volume=None) -> tuple[Tensor, Tensor]:
    """Weighted mean probability per bin.

    Args:
        prob: ``(B, N, h, w)`` probability volume (or one-hot assignments); ``None`` with ``volume``.
        weights: ``(B, 1, h, w)`` non-negative pixel weights, ``None`` for all pixels.
        scope: ``"image"`` → ``(B, N)``; ``"batch"`` → ``(1, N)``.
        volume: the head's fused :class:`~depthbins.discretization.volume.Volume` (training); the
            weighted sums then come from it, with its one-pass backward.

    Returns:
        ``(occupancy, total weight per row)`` — ``(B, N)`` and ``(B,)`` (or ``(1, N)``, ``(1,)``).
    """
    B, N, h, w = volume.shape if volume is not None else prob.shape
    dtype = volume.x.dtype if volume is not None else prob.dtype
    if weights is None:
        weights = torch.ones(B, 1, h, w, dtype=dtype, device=(volume.x if volume is not None else prob).device)
    weights = weights.to(dtype)
    total = volume.weighted_sum(weights) if volume is not None else torch.einsum("bnhw,bhw->bn", prob, weights[:, 0])
    count = weights.sum(dim=(1, 2, 3))
    if scope == "batch":
        total, count = total.sum(0, keepdim=True), count.sum(0, keepdim=True)
    elif scope != "image":
        raise ValueError(f"scope must be one of {SCOPES}, got {scope!r}")
    return total / count.clamp_min(torch.finfo(dtype).tiny).unsqueeze(1), count


def uniformizing_loss(
    prob: Tensor | None,
    valid: Tensor | None = None,
    variant: str = "ii",
    norm: str = "abs",
    scope: str = "image",
    volume=None,
    delta: float | None = None,
) -> Tensor:
    """Uniformizing loss (scalar).

    Args:
        prob: ``(B, N, h, w)`` probability volume (``None`` when ``volume`` is given).
        valid: ``(B, H, W)`` bool auto-mask (True = kept) at the loss resolution (an integer multiple of
            ``h × w``), or float weights ``(B, 1, h, w)``, or ``None`` for all pixels.
        variant: ``"ii"`` (mean probability, default) or ``"i"`` (argmax counts, no gradient).
        norm: ``"abs"`` (default), ``"squared"`` or ``"l2"`` — see the module docstring.
        scope: ``"image"`` (default) or ``"batch"``.
        volume: the head's fused volume, if any (see :func:`bin_occupancy`); same value.
        delta: the rounding width of ``norm="smooth_abs"`` (default ``1/N``).
    """
    if variant not in VARIANTS:
        raise ValueError(f"uniformizing variant must be one of {VARIANTS}, got {variant!r}")
    if norm not in NORMS:
        raise ValueError(f"uniformizing norm must be one of {NORMS}, got {norm!r}")
    shape = volume.shape if volume is not None else (tuple(prob.shape) if prob is not None else ())
    if len(shape) != 4:
        raise ValueError(f"prob must be (B, N, h, w), got {shape}")
    N = shape[1]
    if valid is None:
        weights = None
    elif valid.dim() == 3:
        weights = mask_to_weights(valid, shape[-2:])
    else:
        weights = valid
    if variant == "i":
        if volume is not None:
            w = weights if weights is not None else torch.ones(shape[0], 1, *shape[-2:], dtype=volume.x.dtype, device=volume.x.device)
            count = w.sum(dim=(1, 2, 3))
            total = volume.argmax_totals(w.to(volume.x.dtype))
            if scope == "batch":
                total, count = total.sum(0, keepdim=True), count.sum(0, keepdim=True)
            return uniformity_penalty(total / count.clamp_min(torch.finfo(total.dtype).tiny).unsqueeze(1), count, norm, delta)
        prob = F.one_hot(prob.detach().argmax(1), N).permute(0, 3, 1, 2).to(prob.dtype)
    occupancy, count = bin_occupancy(prob, weights, scope, volume)
    return uniformity_penalty(occupancy, count, norm, delta)


def uniformity_penalty(occupancy: Tensor, count: Tensor, norm: str = "abs", delta: float | None = None) -> Tensor:
    """``Σₙ ‖P_avgⁿ − 1/N‖`` per row of ``occupancy (R, N)``, averaged over the rows whose
    ``count`` of valid pixels is positive (Eq. 8)."""
    N = occupancy.shape[1]
    dev = occupancy - 1.0 / N
    if norm == "abs":
        per_row = dev.abs().sum(1)
    elif norm == "squared":
        per_row = dev.square().sum(1)
    elif norm == "l2":
        per_row = torch.linalg.vector_norm(dev, dim=1)
    elif norm == "smooth_abs":
        d = float(delta) if delta else 1.0 / N
        a = dev.abs()
        per_row = torch.where(a < d, a.square() / (2 * d) + d / 2, a).sum(1)
    else:
        raise ValueError(f"uniformizing norm must be one of {NORMS}, got {norm!r}")
    has_valid = (count > 0).to(per_row.dtype)
    return (per_row * has_valid).sum() / has_valid.sum().clamp_min(1)
