"""The continuous head: Monodepth2's sigmoid disparity (the Table 1 baseline)."""

from __future__ import annotations

import torch
from torch import Tensor

from depthbins.discretization.base import DiscretizationHead, HeadOutput
from depthbins.precision import float32_region


class ContinuousHead(DiscretizationHead):
    """``disp = sigmoid(conv3x3(X))``, shape ``(B, 1, H, W)``.

    Its parameters are named ``conv.weight`` / ``conv.bias`` like Monodepth2's ``dispconv``, so the
    released ``depth.pth`` loads into a decoder built with this head.
    """

    num_bins = None

    def __init__(self, in_channels: int):
        super().__init__()
        self.pad = torch.nn.ReflectionPad2d(1)
        self.conv = torch.nn.Conv2d(int(in_channels), 1, 3)

    @float32_region
    def forward(self, features: Tensor) -> HeadOutput:
        return HeadOutput(disp=torch.sigmoid(self.conv(self.pad(features))))


