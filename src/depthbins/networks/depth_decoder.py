"""Monodepth2's depth decoder with a pluggable output head per scale (paper Fig. 1b).

Five up-convolution blocks (i = 4 … 0): ConvBlock → nearest ×2 upsampling → concat the encoder skip
(for i > 0) → ConvBlock. After blocks 3, 2, 1, 0 a head (a
:class:`~depthbins.discretization.DiscretizationHead`) produces that scale's output — the paper puts
ADDV in four of the five blocks, all but the lowest-resolution one.

Modules live in one ``decoder`` ModuleList in Monodepth2's order (upconvs 4,0 … 0,1, then the heads
for scales 0 … 3), so with :class:`~depthbins.discretization.ContinuousHead` the parameter names are
exactly those of the released ``depth.pth``.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import torch
import torch.nn as nn
from torch import Tensor

from depthbins.discretization.base import DiscretizationHead, HeadOutput

from depthbins.layers import ConvBlock, upsample

NUM_CH_DEC = (16, 32, 64, 128, 256)


class DepthDecoder(nn.Module):
    """Args:
    num_ch_enc: encoder channels (5 values).
    head: callable ``in_channels -> DiscretizationHead`` (e.g. a ``functools.partial`` or a Hydra
        ``_partial_`` config of a head class).
    scales: output scales, subset of 0..3.
    """

    def __init__(self, num_ch_enc: Sequence[int], head: Callable[[int], DiscretizationHead], scales: Sequence[int] = (0, 1, 2, 3), use_skips: bool = True):
        super().__init__()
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
        self.decoder = nn.ModuleList(layers + heads)
        self._index = {s: 10 + k for k, s in enumerate(self.scales)}

    def head(self, scale: int) -> DiscretizationHead:
        return self.decoder[self._index[scale]]

    def forward(self, features: Sequence[Tensor], scales: Sequence[int] | None = None) -> dict[int, HeadOutput]:
        """Encoder features → ``{scale: HeadOutput}``; scale s has resolution ``H/2^s × W/2^s``.

        ``scales`` (default: all of :attr:`scales`) limits which heads run — evaluation and
        prediction need scale 0 only."""
        return {s: self.head(s)(x) for s, x in self.head_inputs(features, scales).items()}

    def head_inputs(self, features: Sequence[Tensor], scales: Sequence[int] | None = None) -> dict[int, Tensor]:
        """Encoder features → ``{scale: the decoder features its head reads (B, C_s, H/2^s, W/2^s)}``."""
        wanted = self._index if scales is None else self._wanted(scales)
        inputs: dict[int, Tensor] = {}
        x = features[-1]
        for k, i in enumerate(range(4, -1, -1)):
            x = self.decoder[2 * k](x)
            x = [upsample(x)]
            if self.use_skips and i > 0:
                x.append(features[i - 1])
            x = self.decoder[2 * k + 1](torch.cat(x, 1))
            if i in wanted:
                inputs[i] = x
        return inputs

    def _wanted(self, scales: Sequence[int]) -> dict[int, int]:
        unknown = sorted(set(scales) - set(self._index))
        if unknown:
            raise ValueError(f"scales {unknown} have no head; this decoder has heads at {list(self.scales)}")
        return {int(s): self._index[int(s)] for s in scales}
