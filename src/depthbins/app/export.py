"""Exporting the depth network with its discretisation head (TorchScript).

:class:`ExportableDepthNet` returns plain tensors at scale 0 — ``disp`` ``(B, 1, H, W)`` and, for
discrete heads, ``prob`` ``(B, N, H, W)`` and ``bins`` ``(B, N)`` — so tracing needs no dataclasses.
"""

from __future__ import annotations

from pathlib import Path

import torch
import torch.nn as nn
from torch import Tensor

from depthbins.networks.depth_net import DepthNet


class ExportableDepthNet(nn.Module):
    def __init__(self, depth_net: DepthNet):
        super().__init__()
        self.depth_net = depth_net

    def forward(self, image: Tensor) -> tuple[Tensor, ...]:
        out = self.depth_net(image, scales=(0,))[0]
        if out.prob is None:
            return (out.disp,)
        return out.disp, out.prob, out.bins


def export_torchscript(depth_net: DepthNet, path: str | Path, height: int, width: int) -> Path:
    """Trace the depth net at ``height × width`` and save it; returns the path."""
    module = ExportableDepthNet(depth_net).eval()
    example = torch.rand(1, 3, height, width)
    with torch.no_grad():
        traced = torch.jit.trace(module, example, check_trace=False)
    path = Path(path)
    traced.save(str(path))
    return path
