"""The networks' stride-1 3×3 convolutions with their weight gradient as one matrix product on the CPU.

In a channels-last training step on the CPU, oneDNN's weight gradient of a 3×3 convolution is slow
for this project's shapes: for the ResNet-18 encoders' and the decoder's stride-1 3×3 convolutions
it took longer than their forward (``bench/net_weight_grad.py``). The weight gradient is a single
product of the output gradient and the im2col matrix of the (padded) input,
:func:`depthbins.discretization.volume.conv3x3_weight_grad`, which the discrete heads' logits
convolution already uses (through the same :func:`~depthbins.discretization.volume.conv3x3_backward`). :class:`Conv3x3ProductGrad` is an ``nn.Conv2d`` whose backward takes that
route for CPU channels-last inputs and is aten's everywhere else (CUDA, NCHW inputs, autocast, no
gradient wanted). Its parameters, state dict and forward are ``nn.Conv2d``'s: :func:`use_product_weight_grad`
swaps the class of a network's eligible convolutions in place, so checkpoints and Monodepth2's
weights load unchanged (``model.product_weight_grad``, on with ``model.channels_last``). Values equal aten's
backward to float32 round-off (the pixels summed in another order; ``tests/test_networks.py``).
"""

from __future__ import annotations

import torch
import torch.nn as nn
import torch.nn.functional as F
from torch import Tensor

from depthbins.discretization.volume import conv3x3_backward, is_channels_last


class _ProductGradConv(torch.autograd.Function):
    """``conv2d(x, W, b, stride 1, padding p)`` with the weight and bias gradients by one product."""

    @staticmethod
    def forward(ctx, x: Tensor, weight: Tensor, bias: Tensor | None, padding: tuple[int, int]):
        ctx.save_for_backward(x, weight)
        ctx.padding = padding
        ctx.has_bias = bias is not None
        return F.conv2d(x, weight, bias, 1, padding)

    @staticmethod
    def backward(ctx, grad: Tensor):
        x, weight = ctx.saved_tensors
        need_x, need_w, need_b = ctx.needs_input_grad[:3]
        grad = grad.contiguous(memory_format=torch.channels_last)
        g_x, g_w, g_b = conv3x3_backward(grad, x, weight, [need_x, need_w, need_b and ctx.has_bias], ctx.padding, product_from=0)
        return g_x, g_w, g_b, None


class Conv3x3ProductGrad(nn.Conv2d):
    """``nn.Conv2d`` (3×3, stride 1, zero padding, one group) whose backward on CPU channels-last
    inputs computes the weight gradient as one im2col product (module docstring)."""

    def forward(self, x: Tensor) -> Tensor:
        if (x.device.type == "cpu" and is_channels_last(x) and torch.is_grad_enabled() and self.weight.requires_grad
                and not torch.is_autocast_enabled("cpu")):  # under autocast the saved tensors' dtypes differ: aten's
            return _ProductGradConv.apply(x, self.weight, self.bias, self.padding)
        return super().forward(x)


#: Smallest output channel count that takes the product. From 64 on it was as fast as oneDNN or
#: faster for every shape of the job's networks at 416×128 (0.53–1.0× its time); the decoder's
#: full- and half-resolution convolutions to 16 and 32 channels were 1.15–1.2× slower by the product
#: (``bench/net_weight_grad.py``).
MIN_OUT_CHANNELS = 64


def eligible(conv: nn.Module, min_out_channels: int | None = None) -> bool:
    """A plain stride-1 3×3 convolution with zero padding, one group and at least
    ``min_out_channels`` (:data:`MIN_OUT_CHANNELS`) output channels."""
    least = MIN_OUT_CHANNELS if min_out_channels is None else min_out_channels
    return (type(conv) in (nn.Conv2d, Conv3x3ProductGrad) and conv.kernel_size == (3, 3) and conv.stride == (1, 1)
            and conv.dilation == (1, 1) and conv.groups == 1 and conv.padding_mode == "zeros" and isinstance(conv.padding, tuple)
            and conv.out_channels >= least)


def use_product_weight_grad(net: nn.Module) -> int:
    """Swap every :func:`eligible` convolution of ``net`` to :class:`Conv3x3ProductGrad` in place (same
    parameters and state dict); returns how many."""
    count = 0
    for module in net.modules():
        if type(module) is nn.Conv2d and eligible(module):
            module.__class__ = Conv3x3ProductGrad
            count += 1
    return count


def plain_convolutions(net: nn.Module) -> nn.Module:
    """Undo :func:`use_product_weight_grad` in place (for copies that never train: the inference
    copy's BatchNorm folding matches ``nn.Conv2d`` exactly); returns ``net``."""
    for module in net.modules():
        if type(module) is Conv3x3ProductGrad:
            module.__class__ = nn.Conv2d
    return net
