"""An inference copy of the depth network: the same function, faster on CPU (and no slower on GPU).

:func:`inference_copy` returns a frozen copy of a :class:`~depthbins.networks.DepthNet` in eval mode
with

- every BatchNorm of the encoder folded into the convolution before it
  (``torch.ao.quantization.fuse_modules``: ``w' = w·γ/σ``, ``b' = (b − μ)·γ/σ + β``), so inference
  runs no normalisation layers;
- the whole network in channels-last memory format, which oneDNN's convolutions and max pooling
  prefer (the probability estimator then takes its softmax over the innermost dimension, see
  :class:`~depthbins.discretization.base.ProbabilityEstimator`).

Outputs equal the eager network's within float32 round-off (≤ 1e-6 on the disparity, tested).
Measured on this project's 2-core CPU at 416×128, B = 12, scale 0 only (``make bench``): about
0.7× the eager time for the continuous head and ADDV-32.

Training keeps the plain network: channels-last made the training step slower here, and the folded
BatchNorm has no batch statistics. The copy does not follow later changes to the original's weights;
:class:`~depthbins.lightning.DepthModule` makes a fresh one at the start of each test or predict run.
"""

from __future__ import annotations

import copy

import torch
import torch.nn as nn
from torch.ao.quantization import fuse_modules

from depthbins.networks.depth_net import DepthNet


def conv_bn_pairs(module: nn.Module) -> list[list[str]]:
    """Names of ``[conv, bn]`` pairs in a torchvision ResNet: ``convK``/``bnK`` siblings and the
    ``downsample`` Sequential's ``0``/``1``."""
    pairs = []
    for name, child in module.named_modules():
        prefix = f"{name}." if name else ""
        for sub, bn in child.named_children():
            if not isinstance(bn, nn.BatchNorm2d):
                continue
            conv_name = sub.replace("bn", "conv") if sub.startswith("bn") else str(int(sub) - 1) if sub.isdigit() else None
            conv = getattr(child, conv_name, None) if conv_name is not None else None
            if isinstance(conv, nn.Conv2d):
                pairs.append([prefix + conv_name, prefix + sub])
    return pairs


def fold_batch_norms(module: nn.Module) -> nn.Module:
    """Fold each BatchNorm2d into its convolution (in place, eval mode); returns ``module``."""
    module.eval()
    pairs = conv_bn_pairs(module)
    return fuse_modules(module, pairs, inplace=True) if pairs else module


@torch.no_grad()
def inference_copy(depth_net: DepthNet, channels_last: bool = True) -> DepthNet:
    """A frozen, eval-mode copy of ``depth_net`` with folded BatchNorms and channels-last convolutions."""
    net = copy.deepcopy(depth_net).eval()
    fold_batch_norms(net.encoder)
    if channels_last:
        net.to(memory_format=torch.channels_last)
    for p in net.parameters():
        p.requires_grad_(False)
    return net
