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


def _reflect_window_weights(n: int, like: Tensor) -> Tensor:
    """``(3, n)``: how often each of ``n`` rows (or columns) appears in the three windows of length
    ``n`` of its reflection-padded (by 1) copy — window 0 sees row 1 twice and not row n − 1,
    window 1 every row once, window 2 row n − 2 twice and not row 0."""
    a = torch.ones(3, n, dtype=like.dtype, device=like.device)
    a[0, n - 1] -= 1
    a[0, 1] += 1
    a[2, 0] -= 1
    a[2, n - 2] += 1
    return a


def reflect_window_means(features: Tensor) -> Tensor:
    """Means of the nine ``H × W`` windows of the reflection-padded (by 1) features: ``(B, C, 3, 3)``.

    Entry ``(i, j)`` is the mean of ``pad(X)[..., i : i + H, j : j + W]`` — the input a 3×3
    convolution's tap ``(i, j)`` sees. It is ``Aᵢᵀ X Bⱼ`` with the small reflection weights of
    ``_reflect_window_weights``: two matrix products over the features as they are stored
    (channels-last or not), and a backward of the same two products (no padded copy, no full-size
    zero-filled gradient per window, as slicing the padded tensor would make).
    """
    B, C, H, W = features.shape
    rows, cols = _reflect_window_weights(H, features), _reflect_window_weights(W, features)
    if features.is_contiguous(memory_format=torch.channels_last) and not features.is_contiguous():
        v = features.permute(0, 2, 3, 1).reshape(B * H, W, C)  # the storage order, C innermost
        per_row = torch.matmul(cols, v).reshape(B, H, 3 * C)  # (B, H, [j, c])
        sums = torch.matmul(rows, per_row).reshape(B, 3, 3, C).permute(0, 3, 1, 2)
    else:
        per_row = torch.matmul(features.reshape(B * C, H, W), cols.t())  # (B·C, H, 3)
        sums = torch.matmul(rows, per_row).reshape(B, C, 3, 3)
    return sums / (H * W)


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
        means of the nine ``H × W`` windows of the padded input that its taps see
        (:func:`reflect_window_means`, two thin matrix products, without padding the features): the
        same value to 1e-7 without an ``N``-channel convolution at full resolution, which would cost
        as much as the probability estimator's (the paper's order, conv then pooling, is the tests' reference).
        """
        return F.conv2d(reflect_window_means(features), self.conv.conv.weight, self.conv.conv.bias)

    def relative_widths(self, features: Tensor) -> Tensor:
        """Sigmoid widths ``(B, N)`` before the cumulative sum: conv → activation → global average
        pooling → 1×1 conv → sigmoid. Without an activation the first two are :meth:`pooled_conv`;
        with one the convolution runs at full resolution (the pooling does not commute with it)."""
        if isinstance(self.act, nn.Identity):
            pooled = self.pooled_conv(features)
        else:
            pooled = self.act(self.conv(features)).mean(dim=(2, 3), keepdim=True)
        return torch.sigmoid(self.widths(pooled)).flatten(1)

    def forward(self, features: Tensor) -> Tensor:
        edges = torch.cumsum(self.relative_widths(features), dim=1)
        # The cumulative sum of positive widths is increasing, so its max is the last element.
        return edges / edges[:, -1:]


class AdaptiveBinsHead(VolumeHead):
    """ADDV head: :class:`~depthbins.discretization.base.ProbabilityEstimator` + :class:`BinsGenerator` + soft-argmax.

    Args:
        in_channels: decoder channels C at this scale.
        num_bins: N ≥ 2 (paper default 32).
        temperature: τ ∈ (0, 1] (paper default 0.5; 1 = no sharpening).
        hidden_activation: activation between the bins generator's conv and pooling (see module doc).
        logits_init: ``default`` | ``zero`` initialisation of the probability estimator's conv.
        logits_kernel: 3 | 1, that conv's kernel (:class:`~depthbins.discretization.base.ProbabilityEstimator`).
    """

    def __init__(self, in_channels: int, num_bins: int = 32, temperature: float = 0.5, hidden_activation: str = "none", logits_init: str = "default",
                 logits_kernel: int = 3):
        super().__init__(in_channels, num_bins, temperature, logits_init, logits_kernel)
        self.bins = BinsGenerator(in_channels, num_bins, hidden_activation)

    def bins_for(self, features: Tensor) -> Tensor:
        return self.bins(features)
