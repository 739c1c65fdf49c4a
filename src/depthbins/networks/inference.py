"""An inference copy of the depth network: the same function, faster on CPU (and no slower on GPU).

:func:`inference_copy` returns a frozen copy of a :class:`~depthbins.networks.depth_net.DepthNet` in eval mode
with

- every BatchNorm of the encoder folded into the convolution before it
  (``torch.ao.quantization.fuse_modules``: ``w' = w·γ/σ``, ``b' = (b − μ)·γ/σ + β``), so inference
  runs no normalisation layers;
- the whole network in channels-last memory format, which oneDNN's convolutions and max pooling
  prefer (the probability estimator then takes its softmax over the innermost dimension, see
  :class:`~depthbins.discretization.base.ProbabilityEstimator`);
- the reflection-padded 3×3 convolutions of large maps computed without the padded copy
  (:class:`BorderFixedConv3x3`), the probability estimators' temperature folded into their logits
  convolution (``w/τ, b/τ``; their ``temperature`` reads 1 in the copy) so that they use it too.

Outputs equal the eager network's within float32 round-off (≤ 1e-6 on the disparity, tested);
``bench/evaluation.py`` times it against the eager network.

Training keeps the plain network: a folded BatchNorm has no batch statistics. The copy does not follow later changes to the original's weights;
:class:`~depthbins.lightning.module.DepthModule` makes a fresh one at the start of each test or predict run.
"""

from __future__ import annotations

import copy

import torch
import torch.nn as nn
import torch.nn.functional as F
from torch import Tensor
from torch.ao.quantization import fuse_modules

from depthbins.networks.depth_net import DepthNet
from depthbins.layers import Conv3x3


class BorderFixedConv3x3(nn.Module):
    """:class:`~depthbins.layers.Conv3x3` (reflection pad, then a 3×3 convolution) without
    materialising the padded input: a zero-padded convolution is exact away from the border, and
    the four border lines are recomputed from reflection-padded two-pixel strips. Bit-identical on
    this CPU in the tests; worth it for large maps only (:attr:`MIN_PIXELS`), below which it falls
    back to pad + conv. Keeps the ``pad``/``conv`` attributes (and so the parameter names)."""

    MIN_PIXELS = 10_000

    def __init__(self, layer: Conv3x3):
        super().__init__()
        self.pad, self.conv = layer.pad, layer.conv

    def forward(self, x: Tensor) -> Tensor:
        H, W = x.shape[-2:]
        if H * W < self.MIN_PIXELS or H < 2 or W < 2:
            return self.conv(self.pad(x))
        w, b = self.conv.weight, self.conv.bias
        y = F.conv2d(x, w, b, padding=1)
        y[:, :, :1] = F.conv2d(F.pad(x[:, :, :2], (1, 1, 1, 0), mode="reflect"), w, b)
        y[:, :, -1:] = F.conv2d(F.pad(x[:, :, -2:], (1, 1, 0, 1), mode="reflect"), w, b)
        y[:, :, :, :1] = F.conv2d(F.pad(x[:, :, :, :2], (1, 0, 1, 1), mode="reflect"), w, b)
        y[:, :, :, -1:] = F.conv2d(F.pad(x[:, :, :, -2:], (0, 1, 1, 1), mode="reflect"), w, b)
        return y


def _replace_reflect_convs(module: nn.Module) -> None:
    for name, child in module.named_children():
        if isinstance(child, Conv3x3) and isinstance(child.pad, nn.ReflectionPad2d):
            setattr(module, name, BorderFixedConv3x3(child))
        else:
            _replace_reflect_convs(child)


def _fold_temperatures(module: nn.Module) -> None:
    from depthbins.discretization.base import ProbabilityEstimator

    for m in module.modules():
        if isinstance(m, ProbabilityEstimator) and m.temperature != 1.0:
            inv_tau = 1.0 / m.temperature
            m.logits.conv.weight.mul_(inv_tau)
            m.logits.conv.bias.mul_(inv_tau)
            m.temperature = 1.0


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
    _fold_temperatures(net)
    _replace_reflect_convs(net)
    if channels_last:
        net.to(memory_format=torch.channels_last)
    for p in net.parameters():
        p.requires_grad_(False)
    return net
