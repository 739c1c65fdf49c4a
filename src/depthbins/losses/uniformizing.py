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


def bin_occupancy(prob: Tensor, weights: Tensor | None = None, scope: str = "image") -> tuple[Tensor, Tensor]:
    """Weighted mean probability per bin.

    Args:
        prob: ``(B, N, h, w)`` probability volume (or one-hot assignments).
        weights: ``(B, 1, h, w)`` non-negative pixel weights, ``None`` for all pixels.
        scope: ``"image"`` → ``(B, N)``; ``"batch"`` → ``(1, N)``.

    Returns:
        ``(occupancy, total weight per row)`` — ``(B, N)`` and ``(B,)`` (or ``(1, N)``, ``(1,)``).
    """
    B, N, h, w = prob.shape
    if weights is None:
        weights = torch.ones(B, 1, h, w, dtype=prob.dtype, device=prob.device)
    weights = weights.to(prob.dtype)
    # weights first: einsum then takes the product as (B, 1, hw) · (B, hw, N), so the gradient it hands
    # prob comes back in the (B, H, W, N) order that the soft-argmax's gradient and a channels-last
    # softmax have (prob first gives it as (B, N, hw), and adding the two layouts transposes a volume)
    total = torch.einsum("bhw,bnhw->bn", weights[:, 0], prob)
    count = weights.sum(dim=(1, 2, 3))
    if scope == "batch":
        total, count = total.sum(0, keepdim=True), count.sum(0, keepdim=True)
    elif scope != "image":
        raise ValueError(f"scope must be one of {SCOPES}, got {scope!r}")
    return total / count.clamp_min(torch.finfo(prob.dtype).tiny).unsqueeze(1), count


def uniformizing_loss(prob: Tensor, valid: Tensor | None = None, variant: str = "ii", norm: str = "abs", scope: str = "image",
                      delta: float | None = None) -> Tensor:
    """Uniformizing loss (scalar).

    Args:
        prob: ``(B, N, h, w)`` probability volume.
        valid: ``(B, H, W)`` bool auto-mask (True = kept) at the loss resolution (an integer multiple of
            ``h × w``), or float weights ``(B, 1, h, w)``, or ``None`` for all pixels.
        variant: ``"ii"`` (mean probability, default) or ``"i"`` (argmax counts, no gradient).
        norm: ``"abs"`` (default), ``"squared"``, ``"l2"`` or ``"smooth_abs"`` — see the module docstring.
        scope: ``"image"`` (default) or ``"batch"``.
        delta: the rounding width of ``norm="smooth_abs"`` (default ``1/N``).
    """
    if variant not in VARIANTS:
        raise ValueError(f"uniformizing variant must be one of {VARIANTS}, got {variant!r}")
    if prob is None or prob.dim() != 4:
        raise ValueError(f"prob must be (B, N, h, w), got {None if prob is None else tuple(prob.shape)}")
    weights = mask_to_weights(valid, prob.shape[-2:]) if valid is not None and valid.dim() == 3 else valid
    if variant == "i":
        prob = F.one_hot(prob.detach().argmax(1), prob.shape[1]).permute(0, 3, 1, 2).to(prob.dtype)
    occupancy, count = bin_occupancy(prob, weights, scope)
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
