"""SSIM loss exactly as Monodepth2 (not kornia's Gaussian-window SSIM, which changes the numbers).

3×3 means (stride 1) over reflection-padded inputs, ``C1 = 0.01²``, ``C2 = 0.03²``; the returned
value is the *loss* ``clamp((1 − SSIM) / 2, 0, 1)`` per pixel and channel.

The target's statistics (its padded image, local mean and mean square) are the same for every
source frame, every scale and the identity loss of one step: :func:`target_statistics` computes
them once and :func:`ssim_loss_to_target` broadcasts them over the sources.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn as nn
import torch.nn.functional as F
from torch import Tensor

C1 = 0.01**2
C2 = 0.03**2


def _box_sum_3x3(x: Tensor) -> Tensor:
    """Sum of every 3×3 window, ``(…, H, W) → (…, H − 2, W − 2)``: rows, then columns (4 adds)."""
    rows = x[..., :-2, :] + x[..., 1:-1, :]
    rows += x[..., 2:, :]
    out = rows[..., :-2] + rows[..., 1:-1]
    out += rows[..., 2:]
    return out


class _BoxMean3x3(torch.autograd.Function):
    """3×3 mean (valid windows) with its adjoint as the backward: the zero-padded (by 2) gradient
    through the same box sum. No intermediate is saved."""

    @staticmethod
    def forward(ctx, x: Tensor) -> Tensor:
        return _box_sum_3x3(x).mul_(1.0 / 9.0)

    @staticmethod
    def backward(ctx, grad: Tensor) -> Tensor:
        return _box_sum_3x3(F.pad(grad, (2, 2, 2, 2))).mul_(1.0 / 9.0)


def box_mean_3x3(x: Tensor) -> Tensor:
    """3×3 mean without padding, ``(B, C, H, W) → (B, C, H − 2, W − 2)``.

    The same box mean as Monodepth2's ``AvgPool2d(3, 1)`` (both within 2e-7 of the float64 mean),
    computed as separable shifted sums with a hand-written adjoint for the backward pass: on the CPU
    ``avg_pool2d``'s or a depthwise 1/9 convolution's backward was a large part of a whole training
    step (``bench/README.md``), and the adjoint of a box sum is a box sum.
    """
    return _BoxMean3x3.apply(x)


def _pad(x: Tensor) -> Tensor:
    return F.pad(x, (1, 1, 1, 1), mode="reflect")


@dataclass
class TargetStatistics:
    """Padded target ``(B, C, H+2, W+2)`` and its local mean and mean square ``(B, C, H, W)``."""

    padded: Tensor
    mean: Tensor
    mean_sq: Tensor


def target_statistics(target: Tensor) -> TargetStatistics:
    """Local statistics of a ``(B, C, H, W)`` target for :func:`ssim_loss_to_target`."""
    padded = _pad(target)
    mean, mean_sq = box_mean_3x3(torch.cat([padded, padded * padded], 1)).chunk(2, dim=1)
    return TargetStatistics(padded, mean, mean_sq)


def ssim_loss_to_target(pred: Tensor, stats: TargetStatistics) -> Tensor:
    """SSIM loss of ``S`` images ``(B, S, C, H, W)`` against one target → ``(B, S, C, H, W)``."""
    B, S, C, H, W = pred.shape
    if stats.mean.shape != (B, C, H, W):
        raise ValueError(f"pred {tuple(pred.shape)} does not match the target statistics {tuple(stats.mean.shape)}")
    xp = _pad(pred.reshape(B, S * C, H, W)).view(B, S, C, H + 2, W + 2)
    maps = torch.cat([xp, xp * xp, xp * stats.padded.unsqueeze(1)], 2)  # (B, S, 3C, H+2, W+2)
    pooled = box_mean_3x3(maps.view(B, S * 3 * C, H + 2, W + 2)).view(B, S, 3 * C, H, W)
    mu_x, xx, xy = pooled.chunk(3, dim=2)
    mu_y, yy = stats.mean.unsqueeze(1), stats.mean_sq.unsqueeze(1)
    sigma_x = xx - mu_x**2
    sigma_y = yy - mu_y**2
    sigma_xy = xy - mu_x * mu_y
    ssim_n = (2 * mu_x * mu_y + C1) * (2 * sigma_xy + C2)
    ssim_d = (mu_x**2 + mu_y**2 + C1) * (sigma_x + sigma_y + C2)
    return torch.clamp((1 - ssim_n / ssim_d) / 2, 0, 1)


def ssim_loss(x: Tensor, y: Tensor) -> Tensor:
    """Per-pixel SSIM loss ``(B, C, H, W)`` of two images ``(B, C, H, W)`` (symmetric in x, y)."""
    if x.shape != y.shape or x.dim() != 4:
        raise ValueError(f"ssim_loss needs two (B, C, H, W) tensors of one shape, got {tuple(x.shape)} and {tuple(y.shape)}")
    return ssim_loss_to_target(x.unsqueeze(1), target_statistics(y))[:, 0]


class SSIM(nn.Module):
    """Module form of :func:`ssim_loss`."""

    def forward(self, x: Tensor, y: Tensor) -> Tensor:
        return ssim_loss(x, y)
