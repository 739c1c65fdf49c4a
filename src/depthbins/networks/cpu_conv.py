"""Stride-1 3×3 convolutions whose weight gradient is one matrix product on the CPU (``accel.product_weight_grad``).

In a channels-last training step on the CPU, oneDNN's weight gradient of a 3×3 convolution is slow
for this project's shapes: for the ResNet-18 encoders', the decoder's and the discrete heads' logits
convolutions it takes longer than their forward. The weight gradient is one product of the output
gradient and the im2col matrix of the (padded) input, ``∂L/∂Wᵀ = cols(X)ᵀ · G``, which a strided
view of the channels-last storage gives with one copy (:func:`conv3x3_weight_grad`).

:class:`ProductGradConv2d` is an ``nn.Conv2d`` whose ``_conv_forward`` takes that backward for CPU
channels-last inputs with a gradient to compute, and aten's everywhere else (CUDA, NCHW inputs,
autocast, evaluation). Its parameters, state dict and forward are ``nn.Conv2d``'s:
:func:`use_product_weight_grad` swaps the class of a network's eligible convolutions in place, so
checkpoints and Monodepth2's weights load unchanged. ``nn.Conv2d`` is the plain form and the tests'
reference: the values are the same to float32 round-off (the pixels summed in another order).
"""

from __future__ import annotations

import torch
import torch.nn as nn
import torch.nn.functional as F
from torch import Tensor

#: Output channels from which a convolution takes the product by default — the discrete heads' logits
#: convolutions (N >= 32 bins). DepthPoseModel asks 64 of the networks, whose 16- and 32-channel
#: decoder convolutions had as fast a weight gradient from oneDNN (bench/README.md).
MIN_OUT_CHANNELS = 32
#: Bytes of the im2col matrix built at a time (a batch is split into as many images as fit).
COLS_BYTES = 32 * 2**20


def conv3x3_weight_grad(grad: Tensor, x: Tensor) -> Tensor:
    """``∂L/∂W (N, C, 3, 3)`` of the valid 3×3 convolution of ``x (b, C, h + 2, w + 2)`` whose output
    ``(b, N, h, w)`` has the gradient ``grad``: ``cols(X)ᵀ · G`` per :data:`COLS_BYTES` of the im2col
    matrix (a strided view of ``x``'s storage, ``[..., i, j, c]`` = tap ``(i, j)`` of channel ``c``)."""
    b, N, h, w = grad.shape
    C = x.shape[1]
    xs = x.permute(0, 2, 3, 1)
    sb, sh, sw, sc = xs.stride()
    windows = xs.as_strided((b, h, w, 3, 3, C), (sb, sh, sw, sh, sw, sc))
    g = grad.permute(0, 2, 3, 1)
    per = max(1, COLS_BYTES // max(1, h * w * 9 * C * x.element_size()))
    g_wt = x.new_zeros(9 * C, N)
    for start in range(0, b, per):
        n = min(b, start + per) - start
        g_wt.addmm_(windows[start:start + n].reshape(n * h * w, 9 * C).t(), g[start:start + n].reshape(n * h * w, N))
    return g_wt.view(3, 3, C, N).permute(3, 2, 0, 1)


class _ProductGradConv(torch.autograd.Function):
    """``conv2d(x, W, b, stride 1, padding p)`` with the weight gradient by one product."""

    @staticmethod
    def forward(ctx, x: Tensor, weight: Tensor, bias: Tensor | None, padding: tuple[int, int]):
        ctx.save_for_backward(x, weight)
        ctx.padding, ctx.has_bias = padding, bias is not None
        return F.conv2d(x, weight, bias, 1, padding)

    @staticmethod
    def backward(ctx, grad: Tensor):
        x, weight = ctx.saved_tensors
        need_x, need_w, need_b = ctx.needs_input_grad[:3]
        grad = grad.contiguous(memory_format=torch.channels_last)
        g_x = g_w = g_b = None
        if need_x:
            g_x = torch.ops.aten.convolution_backward(grad, x, weight, [weight.shape[0]], [1, 1], list(ctx.padding), [1, 1], False, [0, 0], 1,
                                                      [True, False, False])[0]
        if need_w:
            ph, pw = ctx.padding
            padded = F.pad(x, (pw, pw, ph, ph)).contiguous(memory_format=torch.channels_last) if ph or pw else x
            g_w = conv3x3_weight_grad(grad, padded)
        if need_b and ctx.has_bias:
            g_b = grad.sum((0, 2, 3))
        return g_x, g_w, g_b, None


class ProductGradConv2d(nn.Conv2d):
    """``nn.Conv2d`` (3×3, stride 1, zero padding, one group) whose backward on CPU channels-last
    inputs takes the weight gradient as one product (module docstring)."""

    def _conv_forward(self, x: Tensor, weight: Tensor, bias: Tensor | None) -> Tensor:
        channels_last = x.dim() == 4 and x.is_contiguous(memory_format=torch.channels_last) and not x.is_contiguous()
        if x.device.type == "cpu" and channels_last and torch.is_grad_enabled() and weight.requires_grad and not torch.is_autocast_enabled("cpu"):
            return _ProductGradConv.apply(x, weight, bias, self.padding)
        return super()._conv_forward(x, weight, bias)


def eligible(conv: nn.Module, min_out_channels: int = MIN_OUT_CHANNELS) -> bool:
    """A plain stride-1 3×3 convolution with zero padding, one group and at least ``min_out_channels`` outputs."""
    return (type(conv) is nn.Conv2d and conv.kernel_size == (3, 3) and conv.stride == (1, 1) and conv.dilation == (1, 1)
            and conv.groups == 1 and conv.padding_mode == "zeros" and isinstance(conv.padding, tuple) and conv.out_channels >= min_out_channels)


def use_product_weight_grad(net: nn.Module, min_out_channels: int = MIN_OUT_CHANNELS) -> int:
    """Swap every :func:`eligible` convolution of ``net`` to :class:`ProductGradConv2d` in place; returns how many."""
    count = 0
    for module in net.modules():
        if eligible(module, min_out_channels):
            module.__class__ = ProductGradConv2d
            count += 1
    return count


def plain_convolutions(net: nn.Module) -> nn.Module:
    """Undo :func:`use_product_weight_grad` in place (copies that never train); returns ``net``."""
    for module in net.modules():
        if type(module) is ProductGradConv2d:
            module.__class__ = nn.Conv2d
    return net
