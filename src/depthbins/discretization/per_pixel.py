"""Per-pixel bins: a probability volume over bins that each pixel places for itself.

ADDV's bins generator pools the decoder features into one set of bins per image. This head, in the
spirit of AdaBins' adaptive bins (Bhat et al., CVPR 2021) taken to the pixel, predicts them at every
pixel from the same features: a reflection-padded 3×3 convolution (C → N) → sigmoid (positive
relative widths) → cumulative sum over N → divide by the last, giving bins ``b(u, v) ∈ (0, 1]ᴺ``,
increasing, with ``b_N = 1`` at every pixel. The probability estimator (Eqs. 4, 11, with τ) and the
soft-argmax (Eq. 6, ``d = Σₙ bₙ Pₙ`` pixel by pixel) are the discrete heads' own, and so are the
uniformizing loss (over the bins' indices) and the volume's uncertainty sources (``entropy``,
``std``, ``depth_std``), which read per-pixel bins as they are.

``placement="edges"`` (the default) takes the normalised cumulative widths themselves as the bins,
as ADDV does; ``"centers"`` takes the middle of each width, ``cumsum − w/2`` normalised, as AdaBins
places its bin centres.
"""

from __future__ import annotations

import torch
from torch import Tensor

from depthbins.discretization.base import VolumeHead
from depthbins.layers import Conv3x3

PLACEMENTS = ("edges", "centers")


class PerPixelBinsHead(VolumeHead):
    """Probability estimator + per-pixel bins + soft-argmax: ``(B, C, H, W)`` → ``disp``, ``prob``
    and ``bins``, all ``(B, ·, H, W)``.

    Args:
        in_channels: decoder channels C at this scale.
        num_bins: N ≥ 2.
        temperature: τ ∈ (0, 1].
        placement: ``edges`` | ``centers`` (see the module docstring).
        logits_init: ``default`` | ``zero`` initialisation of the probability estimator's conv.
        logits_kernel: 3 | 1, that conv's kernel.
    """

    def __init__(self, in_channels: int, num_bins: int = 32, temperature: float = 0.5, placement: str = "edges", logits_init: str = "default",
                 logits_kernel: int = 3):
        super().__init__(in_channels, num_bins, temperature, logits_init, logits_kernel)
        if placement not in PLACEMENTS:
            raise ValueError(f"placement must be one of {PLACEMENTS}, got {placement!r}")
        self.placement = placement
        self.widths = Conv3x3(in_channels, num_bins)

    def bins_for(self, features: Tensor) -> Tensor:
        """``(B, N, H, W)`` increasing bins in ``(0, 1]`` at every pixel."""
        widths = torch.sigmoid(self.widths(features))
        edges = torch.cumsum(widths, dim=1)
        values = edges - 0.5 * widths if self.placement == "centers" else edges
        return values / edges[:, -1:]
