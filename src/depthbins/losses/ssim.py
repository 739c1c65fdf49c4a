"""SSIM loss exactly as Monodepth2 (not kornia's Gaussian-window SSIM, which changes the numbers).

3×3 average pooling (stride 1) over reflection-padded inputs, ``C1 = 0.01²``, ``C2 = 0.03²``; the
returned value is the *loss* ``clamp((1 − SSIM) / 2, 0, 1)`` per pixel and channel.
"""

from __future__ import annotations

import torch
import torch.nn as nn
import torch.nn.functional as F
from torch import Tensor

C1 = 0.01**2
C2 = 0.03**2


def ssim_loss(x: Tensor, y: Tensor) -> Tensor:
    """Per-pixel SSIM loss ``(B, C, H, W)`` of two images ``(B, C, H, W)`` (symmetric in x, y).

    The five local statistics are pooled in one ``avg_pool2d`` call over the stacked maps
    ``[x, y, x², y², xy]``; per element this is the same arithmetic as five separate pools.
    """
    if x.shape != y.shape or x.dim() != 4:
        raise ValueError(f"ssim_loss needs two (B, C, H, W) tensors of one shape, got {tuple(x.shape)} and {tuple(y.shape)}")
    x = F.pad(x, (1, 1, 1, 1), mode="reflect")
    y = F.pad(y, (1, 1, 1, 1), mode="reflect")
    pooled = F.avg_pool2d(torch.cat([x, y, x * x, y * y, x * y], 1), 3, 1)
    mu_x, mu_y, xx, yy, xy = pooled.chunk(5, dim=1)
    sigma_x = xx - mu_x**2
    sigma_y = yy - mu_y**2
    sigma_xy = xy - mu_x * mu_y
    ssim_n = (2 * mu_x * mu_y + C1) * (2 * sigma_xy + C2)
    ssim_d = (mu_x**2 + mu_y**2 + C1) * (sigma_x + sigma_y + C2)
    return torch.clamp((1 - ssim_n / ssim_d) / 2, 0, 1)


class SSIM(nn.Module):
    """Module form of :func:`ssim_loss`."""

    def forward(self, x: Tensor, y: Tensor) -> Tensor:
        return ssim_loss(x, y)
