"""ADDV: the Adaptive Discrete Disparity Volume (paper Sec. 3.2 and Eq. 11).

Two components read the same decoder features ``X (B, C, H, W)``:

- **probability estimator** — conv → N logits ``Y`` → ``P = softmax(Y / τ)`` (Eq. 4 with the
  sharpening temperature of Eq. 11; ``τ = 1`` disables sharpening);
- **bins generator** — conv (C → N) → global average pooling (``N × 1 × 1``) → 1×1 conv (N → N) →
  sigmoid (positive relative widths) → cumulative sum → divide by the max, giving per-image bins
  ``b ∈ (0, 1]ᴺ``, strictly increasing, with ``b_N = 1`` exactly;

and the soft-argmax ``d = Σₙ bₙ Pₙ`` (Eq. 6) combines them into the normalised disparity.

The bins live in normalised disparity, like the continuous head's sigmoid and like UD/SID here. The
paper does not say whether anything sits between the first conv and the pooling; the literal reading
(nothing) is the default, ``hidden_activation="elu"|"relu"`` is the option.
"""

from __future__ import annotations

import torch
import torch.nn as nn
import torch.nn.functional as F
from torch import Tensor

from depthbins.discretization.base import ProbabilityEstimator, VolumeHead  # noqa: F401  (ProbabilityEstimator: the docs)
from depthbins.layers import Conv3x3

_ACTIVATIONS = {"none": nn.Identity, "elu": nn.ELU, "relu": nn.ReLU}


class BinsGenerator(nn.Module):
    """Features ``(B, C, H, W)`` → adaptive bins ``(B, N)`` in ``(0, 1]`` (increasing, max = 1)."""

    def __init__(self, in_channels: int, num_bins: int, hidden_activation: str = "none"):
        super().__init__()
        if hidden_activation not in _ACTIVATIONS:
            raise ValueError(f"hidden_activation must be one of {sorted(_ACTIVATIONS)}, got {hidden_activation!r}")
        self.conv = Conv3x3(in_channels, num_bins)
        self.act = _ACTIVATIONS[hidden_activation]()
        self.widths = nn.Conv2d(num_bins, num_bins, 1)

    def pooled_conv(self, features: Tensor) -> Tensor:
        """``GAP(conv3x3(pad(X)))`` ``(B, N, 1, 1)`` without the full-resolution convolution.

        A convolution is linear, so the spatial mean of its output equals the kernel applied to the
        means of the nine ``H × W`` windows of the padded input that its taps see. Those window means
        ``(B, C, 3, 3)`` cost two passes of sums, instead of an ``N``-channel convolution at full
        resolution (15× faster forward + backward at 416×128, N = 128; the same value to 1e-7,
        ``literal_pooled_conv`` is kept for the tests).
        """
        xp = self.conv.pad(features)
        H, W = features.shape[-2:]
        if xp.is_contiguous(memory_format=torch.channels_last) and not xp.is_contiguous():
            v = xp.permute(0, 2, 3, 1)  # channels-last (the inference copy): sum with C innermost
            cols = torch.stack([v[:, :, j : j + W].sum(2) for j in range(3)], -1)  # (B, H+2, C, 3)
            window_means = torch.stack([cols[:, i : i + H].sum(1) for i in range(3)], -2) / (H * W)
        else:
            cols = torch.stack([xp[..., j : j + W].sum(-1) for j in range(3)], -1)  # (B, C, H+2, 3)
            window_means = torch.stack([cols[..., i : i + H, :].sum(-2) for i in range(3)], -2) / (H * W)
        return F.conv2d(window_means, self.conv.conv.weight, self.conv.conv.bias)

    def literal_pooled_conv(self, features: Tensor) -> Tensor:
        """The paper's order, conv then global average pooling (reference for :meth:`pooled_conv`)."""
        return self.conv(features).mean(dim=(2, 3), keepdim=True)

    def relative_widths(self, features: Tensor) -> Tensor:
        """Sigmoid widths ``(B, N)`` before the cumulative sum."""
        pooled = self.pooled_conv(features)  # conv → global average pooling
        return torch.sigmoid(self.widths(self.act(pooled))).flatten(1)

    def forward(self, features: Tensor) -> Tensor:
        edges = torch.cumsum(self.relative_widths(features), dim=1)
        # The cumulative sum of positive widths is increasing, so its max is the last element.
        return edges / edges[:, -1:]


class AdaptiveBinsHead(VolumeHead):
    """ADDV head: :class:`ProbabilityEstimator` + :class:`BinsGenerator` + soft-argmax.

    Args:
        in_channels: decoder channels C at this scale.
        num_bins: N ≥ 2 (paper default 32).
        temperature: τ ∈ (0, 1] (paper default 0.5; 1 = no sharpening).
        hidden_activation: activation between the bins generator's conv and pooling (see module doc).
        logits_init: ``default`` | ``zero`` initialisation of the probability estimator's conv.
    """

    def __init__(self, in_channels: int, num_bins: int = 32, temperature: float = 0.5, hidden_activation: str = "none", logits_init: str = "default"):
        super().__init__(in_channels, num_bins, temperature, logits_init)
        self.bins = BinsGenerator(in_channels, num_bins, hidden_activation)

    def bins_for(self, features: Tensor) -> Tensor:
        return self.bins(features)
