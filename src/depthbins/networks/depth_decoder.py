"""Monodepth2's depth decoder with a pluggable output head per scale (paper Fig. 1b).

Five up-convolution blocks (i = 4 … 0): ConvBlock → nearest ×2 upsampling → concat the encoder skip
(for i > 0) → ConvBlock. After blocks 3, 2, 1, 0 a head (a
:class:`~depthbins.discretization.base.DiscretizationHead`) produces that scale's output — the paper puts
ADDV in four of the five blocks, all but the lowest-resolution one.

Modules live in one ``decoder`` ModuleList in Monodepth2's order (upconvs 4,0 … 0,1, then the heads
for scales 0 … 3), so with :class:`~depthbins.discretization.continuous.ContinuousHead` the parameter names are
exactly those of the released ``depth.pth``.

Two options serve the trainable uncertainties of Poggi et al. (CVPR 2020; :mod:`depthbins.losses.likelihood`):

- ``sigma``: each scale also predicts a per-pixel scale ``σ > 0`` from the features its head reads, a
  reflection-padded 3×3 convolution of its own beside any head (``HeadOutput.sigma``). ``exp``
  (default) reads the convolution as ``log σ``; ``softplus`` takes ``σ = softplus(x + log(e − 1))``.
  The convolution starts at zero, so ``σ ≡ 1`` at the first step either way. These modules come after
  the heads in ``decoder``'s order: Monodepth2's names are unchanged.
- ``dropout``: channel-wise dropout (``F.dropout2d``: whole feature maps) with that probability
  after each of the ten decoder blocks, in training and, for the ``drop`` source, at evaluation
  (:func:`sampling_dropout`, Monte Carlo dropout) — where and how mono-uncertainty's decoder drops
  (p = 0.2 there, ``trained_uncertainty=drop``). Element-wise dropout would be the other reading.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import contextlib
import math

import torch
import torch.nn as nn
import torch.nn.functional as F
from torch import Tensor

from depthbins.discretization.base import DiscretizationHead, HeadOutput

from depthbins.layers import Conv3x3, ConvBlock, upsample

NUM_CH_DEC = (16, 32, 64, 128, 256)
#: ``model.depth_net.sigma``: how the σ convolution's output becomes ``σ > 0``.
SIGMA_ACTIVATIONS = ("exp", "softplus")
_SOFTPLUS_SHIFT = math.log(math.e - 1.0)  # softplus(0 + shift) = 1


class DepthDecoder(nn.Module):
    """Monodepth2's depth decoder (five upsampling stages with skips), with a discretisation head at each output scale.

    Args:
        num_ch_enc: encoder channels (5 values).
        head: callable ``in_channels -> DiscretizationHead`` (e.g. a ``functools.partial`` or a Hydra
            ``_partial_`` config of a head class).
        scales: output scales, subset of 0..3.
        sigma: ``None`` (no σ), ``exp`` or ``softplus`` (module docstring).
        dropout: the decoder's dropout probability in ``[0, 1)`` (module docstring).
    """

    def __init__(self, num_ch_enc: Sequence[int], head: Callable[[int], DiscretizationHead], scales: Sequence[int] = (0, 1, 2, 3), use_skips: bool = True,
                 sigma: str | None = None, dropout: float = 0.0):
        super().__init__()
        if sigma is not None and sigma not in SIGMA_ACTIVATIONS:
            raise ValueError(f"model.depth_net.sigma must be null or one of {SIGMA_ACTIVATIONS}, got {sigma!r}")
        if not 0.0 <= float(dropout) < 1.0:
            raise ValueError(f"model.depth_net.dropout must lie in [0, 1), got {dropout!r}")
        self.sigma = sigma
        self.dropout = float(dropout)
        #: dropout also outside training (the ``drop`` source's passes; :func:`sampling_dropout`)
        self.sampling = False
        self.scales = tuple(sorted(int(s) for s in scales))
        if not self.scales or not set(self.scales) <= {0, 1, 2, 3}:
            raise ValueError(f"scales must be a non-empty subset of 0..3, got {scales!r}")
        self.use_skips = use_skips
        self.num_ch_enc = list(num_ch_enc)
        layers: list[nn.Module] = []
        for i in range(4, -1, -1):
            ch_in = self.num_ch_enc[-1] if i == 4 else NUM_CH_DEC[i + 1]
            layers.append(ConvBlock(ch_in, NUM_CH_DEC[i]))
            ch_in = NUM_CH_DEC[i] + (self.num_ch_enc[i - 1] if use_skips and i > 0 else 0)
            layers.append(ConvBlock(ch_in, NUM_CH_DEC[i]))
        heads = [head(NUM_CH_DEC[s]) for s in self.scales]
        sigmas = [Conv3x3(NUM_CH_DEC[s], 1) for s in self.scales] if sigma is not None else []
        for conv in sigmas:  # σ ≡ 1 at the start: the photometric loss as without σ
            nn.init.zeros_(conv.conv.weight)
            nn.init.zeros_(conv.conv.bias)
        self.decoder = nn.ModuleList(layers + heads + sigmas)
        self._index = {s: 10 + k for k, s in enumerate(self.scales)}

    def head(self, scale: int) -> DiscretizationHead:
        return self.decoder[self._index[scale]]

    def forward(self, features: Sequence[Tensor], scales: Sequence[int] | None = None) -> dict[int, HeadOutput]:
        """Encoder features → ``{scale: HeadOutput}``; scale s has resolution ``H/2^s × W/2^s``.

        ``scales`` (default: all of ``scales``) limits which heads run — evaluation and
        prediction need scale 0 only."""
        outputs = {}
        for s, x in self.head_inputs(features, scales).items():
            outputs[s] = out = self.head(s)(x)
            if self.sigma is not None:
                out.sigma = self.sigma_of(s, x)
        return outputs

    def sigma_of(self, scale: int, features: Tensor) -> Tensor:
        """``σ (B, 1, H_s, W_s) > 0`` at ``scale`` from the features its head reads (``sigma`` set)."""
        y = self.decoder[10 + len(self.scales) + self.scales.index(scale)](features).float()
        return torch.exp(y) if self.sigma == "exp" else F.softplus(y + _SOFTPLUS_SHIFT)

    def _drop(self, x: Tensor) -> Tensor:
        if self.dropout and (self.training or self.sampling):
            return F.dropout2d(x, self.dropout, training=True)
        return x

    def head_inputs(self, features: Sequence[Tensor], scales: Sequence[int] | None = None) -> dict[int, Tensor]:
        """Encoder features → ``{scale: the decoder features its head reads (B, C_s, H/2^s, W/2^s)}``."""
        wanted = self._index if scales is None else self._wanted(scales)
        inputs: dict[int, Tensor] = {}
        x = features[-1]
        for k, i in enumerate(range(4, -1, -1)):
            x = self._drop(self.decoder[2 * k](x))
            x = [upsample(x)]
            if self.use_skips and i > 0:
                x.append(features[i - 1])
            x = self._drop(self.decoder[2 * k + 1](torch.cat(x, 1)))
            if i in wanted:
                inputs[i] = x
        return inputs

    def _wanted(self, scales: Sequence[int]) -> dict[int, int]:
        unknown = sorted(set(scales) - set(self._index))
        if unknown:
            raise ValueError(f"scales {unknown} have no head; this decoder has heads at {list(self.scales)}")
        return {int(s): self._index[int(s)] for s in scales}


@contextlib.contextmanager
def sampling_dropout(module: nn.Module):
    """Within the block, every :class:`DepthDecoder` in ``module`` applies its dropout in eval mode
    too (Monte Carlo dropout: each forward pass draws another mask); BatchNorm stays in eval mode."""
    decoders = [m for m in module.modules() if isinstance(m, DepthDecoder)]
    before = [d.sampling for d in decoders]
    for d in decoders:
        d.sampling = True
    try:
        yield
    finally:
        for d, b in zip(decoders, before):
            d.sampling = b
