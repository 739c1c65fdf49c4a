"""Monodepth2's pose decoder: 1×1 squeeze, three convolutions, mean pooling, 0.01 output scale."""

from __future__ import annotations

from collections.abc import Sequence

import torch
import torch.nn as nn
from torch import Tensor


class PoseDecoder(nn.Module):
    """Encoder features of an image pair → axis-angle and translation.

    Args:
        num_ch_enc: encoder channels; only the last (512 for ResNet-18) is used.
        num_input_features: feature sets concatenated after the squeeze (1 for the separate pose net).
        num_frames_to_predict_for: motions predicted; the released ``pose.pth`` has 2. Only the first
            is used by training (Monodepth2 does the same).

    Shapes: ``forward([features])`` → ``axisangle, translation`` each ``(B, F, 1, 3)``.
    Parameter names ``net.0 … net.3`` match the released ``pose.pth``.
    """

    def __init__(self, num_ch_enc: Sequence[int], num_input_features: int = 1, num_frames_to_predict_for: int = 2, stride: int = 1):
        super().__init__()
        self.num_input_features = num_input_features
        self.num_frames_to_predict_for = num_frames_to_predict_for
        self.net = nn.ModuleList(
            [
                nn.Conv2d(num_ch_enc[-1], 256, 1),  # squeeze
                nn.Conv2d(num_input_features * 256, 256, 3, stride, 1),
                nn.Conv2d(256, 256, 3, stride, 1),
                nn.Conv2d(256, 6 * num_frames_to_predict_for, 1),
            ]
        )
        self.relu = nn.ReLU()

    def forward(self, input_features: Sequence[Sequence[Tensor]]) -> tuple[Tensor, Tensor]:
        squeeze, pose0, pose1, pose2 = self.net
        out = torch.cat([self.relu(squeeze(f[-1])) for f in input_features], 1)
        out = self.relu(pose0(out))
        out = self.relu(pose1(out))
        out = pose2(out)
        out = 0.01 * out.mean(3).mean(2).view(-1, self.num_frames_to_predict_for, 1, 6)
        return out[..., :3], out[..., 3:]
