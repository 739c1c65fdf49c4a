"""Small building blocks of the Monodepth2 decoders (reflection-padded 3×3 conv, conv + ELU, ×2 upsampling)."""

from __future__ import annotations

import torch.nn as nn
import torch.nn.functional as F
from torch import Tensor


class Conv3x3(nn.Module):
    """Reflection-padded 3×3 convolution. Attribute names (``pad``, ``conv``) match Monodepth2's."""

    def __init__(self, in_channels: int, out_channels: int, use_refl: bool = True):
        super().__init__()
        self.pad = nn.ReflectionPad2d(1) if use_refl else nn.ZeroPad2d(1)
        self.conv = nn.Conv2d(int(in_channels), int(out_channels), 3)

    def forward(self, x: Tensor) -> Tensor:
        return self.conv(self.pad(x))


class Conv1x1(nn.Module):
    """A 1×1 convolution with :class:`Conv3x3`'s attribute names (``pad`` is the identity)."""

    def __init__(self, in_channels: int, out_channels: int):
        super().__init__()
        self.pad = nn.Identity()
        self.conv = nn.Conv2d(int(in_channels), int(out_channels), 1)

    def forward(self, x: Tensor) -> Tensor:
        return self.conv(x)


class ConvBlock(nn.Module):
    """:class:`Conv3x3` followed by ELU."""

    def __init__(self, in_channels: int, out_channels: int):
        super().__init__()
        self.conv = Conv3x3(in_channels, out_channels)
        self.nonlin = nn.ELU(inplace=True)

    def forward(self, x: Tensor) -> Tensor:
        return self.nonlin(self.conv(x))


def upsample(x: Tensor) -> Tensor:
    """Nearest-neighbour ×2 upsampling ``(B, C, H, W) → (B, C, 2H, 2W)``."""
    return F.interpolate(x, scale_factor=2, mode="nearest")
