"""Photometric error (paper Eq. 1) and per-pixel minimum reprojection with auto-masking (Eq. 2).

``pe(I₁, I₂) = α₁/2 · (1 − SSIM(I₁, I₂)) + (1 − α₁) · |I₁ − I₂|`` with α₁ = 0.85, both terms averaged
over colour channels — Monodepth2's ``compute_reprojection_loss`` (its SSIM already returns
``(1 − SSIM)/2``).

Auto-masking (Monodepth2): the identity errors ``pe(I_t, I_t')`` of the *unwarped* sources join the
reprojection errors, and the per-pixel minimum is taken over all of them together. Pixels where an
identity error wins are the masked ones; they still contribute that (identity) error to the mean. A
tiny Gaussian noise (σ = 1e-5) is added to the identity errors to break ties, as Monodepth2 does.
"""

from __future__ import annotations

import torch
from torch import Tensor

from depthbins.compiling import compiled as compiled_form
from depthbins.losses.ssim import TargetStatistics, ssim_loss_to_target, target_statistics

#: Monodepth2's tie-breaking noise on the identity reprojection error.
IDENTITY_NOISE = 1e-5


def photometric_error(pred: Tensor, target: Tensor, ssim_weight: float = 0.85, target_stats: TargetStatistics | None = None,
                      compiled: bool = False) -> Tensor:
    """``pe`` of every source against the target.

    Args:
        pred: ``(B, S, 3, H, W)`` warped (or identity) sources.
        target: ``(B, 3, H, W)`` target image.
        ssim_weight: α₁ (0 disables SSIM, as Monodepth2's ``no_ssim``).
        target_stats: :func:`~depthbins.losses.ssim.target_statistics` of ``target``, to reuse
            across calls with the same target.
        compiled: run the SSIM + L1 arithmetic through ``torch.compile``
            (:mod:`depthbins.compiling`): the same values to float32 round-off, its chains of
            elementwise passes fused.

    Returns:
        ``(B, S, H, W)`` per-pixel error.
    """
    if pred.dim() != 5 or pred.shape[0] != target.shape[0] or pred.shape[2:] != target.shape[1:]:
        raise ValueError(f"pred must be (B, S, C, H, W) matching target (B, C, H, W); got {tuple(pred.shape)}, {tuple(target.shape)}")
    if ssim_weight == 0:
        return (target.unsqueeze(1) - pred).abs().mean(2)
    stats = target_stats if target_stats is not None else target_statistics(target)
    kernel = compiled_form(_photometric_kernel) if compiled else _photometric_kernel
    return kernel(pred, target, stats.padded, stats.mean, stats.mean_sq, float(ssim_weight))


def _photometric_kernel(pred: Tensor, target: Tensor, padded: Tensor, mean: Tensor, mean_sq: Tensor, ssim_weight: float) -> Tensor:
    """α₁ SSIM-loss + (1 − α₁) L1, averaged over channels, ``(B, S, H, W)``; tensors only, so that
    ``torch.compile`` traces it as one graph."""
    l1 = (target.unsqueeze(1) - pred).abs().mean(2)
    ssim = ssim_loss_to_target(pred, TargetStatistics(padded, mean, mean_sq)).mean(2)
    return ssim_weight * ssim + (1 - ssim_weight) * l1


def min_reprojection(
    reprojection: Tensor,
    identity: Tensor | None = None,
    noise: float = IDENTITY_NOISE,
    average: bool = False,
    generator: torch.Generator | None = None,
) -> tuple[Tensor, Tensor]:
    """Per-pixel minimum over sources, with auto-masking when ``identity`` is given.

    Args:
        reprojection: ``(B, S, H, W)`` errors of the warped sources.
        identity: ``(B, S, H, W)`` errors of the unwarped sources, or ``None`` (no auto-masking).
        noise: standard deviation of the tie-breaking noise added to ``identity``.
        average: Monodepth2's ``avg_reprojection``: average over sources instead of the minimum.

    Returns:
        ``(loss_map (B, H, W), valid (B, H, W) bool)`` where ``valid`` marks the pixels a reprojection
        won (Monodepth2's ``identity_selection``); all True without auto-masking.
    """
    if average:
        reprojection = reprojection.mean(1, keepdim=True)
    if identity is None:
        loss_map = reprojection.min(1).values if reprojection.shape[1] > 1 else reprojection[:, 0]
        return loss_map, torch.ones_like(loss_map, dtype=torch.bool)
    return select_min(reprojection, tie_broken_identity(identity, noise, average, generator))


def tie_broken_identity(identity: Tensor, noise: float = IDENTITY_NOISE, average: bool = False, generator: torch.Generator | None = None) -> Tensor:
    """The identity errors as :func:`min_reprojection` compares them: averaged over the sources with
    ``average`` (``(B, 1, H, W)``), plus the tie-breaking noise (drawn here, once for the batch:
    the objective's per-image stages slice one draw, so that they use the random stream as one
    whole-batch call does)."""
    if average:
        identity = identity.mean(1, keepdim=True)
    if noise:
        identity = identity + torch.randn(identity.shape, device=identity.device, dtype=identity.dtype, generator=generator) * noise
    return identity


def select_min(reprojection: Tensor, identity: Tensor) -> tuple[Tensor, Tensor]:
    """``(loss_map, valid)`` of :func:`min_reprojection` from reprojection errors (already averaged
    over the sources for ``avg_reprojection``) and :func:`tie_broken_identity`'s identity errors."""
    combined = torch.cat([identity, reprojection], 1)
    loss_map, idx = combined.min(1)
    return loss_map, idx >= identity.shape[1]
