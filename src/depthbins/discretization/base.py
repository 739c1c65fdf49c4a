"""The interface every discretisation head implements, and the soft-argmax (paper Eq. 6).

Bins live in **normalised disparity** ``[0, 1]``, the space of Monodepth2's sigmoid output: the
soft-argmax ``disp = Σₙ bₙ Pₙ`` therefore goes through the same
:func:`~depthbins.geometry.disp_to_depth` as the continuous head, and every strategy is evaluated
through one code path.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn as nn
import torch.nn.functional as F
from torch import Tensor

from depthbins.networks.layers import Conv3x3


@dataclass
class HeadOutput:
    """What a head returns at one decoder scale.

    Attributes:
        disp: ``(B, 1, H, W)`` normalised disparity in ``[0, 1]``.
        prob: ``(B, N, H, W)`` probability volume over the bins (discrete heads), else ``None``.
        bins: ``(B, N)`` representative values in normalised disparity (discrete heads), else ``None``.
    """

    disp: Tensor
    prob: Tensor | None = None
    bins: Tensor | None = None


def soft_argmax(prob: Tensor, bins: Tensor) -> Tensor:
    """Soft-argmax ``d(u,v) = Σₙ bₙ · Pⁿ(u,v)`` (paper Eq. 6).

    The paper describes it as an element-wise product of the broadcast bins with the volume, summed
    over N; this computes the same sum as one batched contraction, without materialising the
    ``(B, N, H, W)`` product.

    Args:
        prob: ``(B, N, H, W)`` probabilities (sum to 1 over N).
        bins: ``(B, N)`` per-image bins, or ``(N,)`` bins shared by the batch.

    Returns:
        ``(B, 1, H, W)`` expected value.
    """
    if prob.dim() != 4:
        raise ValueError(f"prob must be (B, N, H, W), got {tuple(prob.shape)}")
    if bins.dim() == 1:
        bins = bins.expand(prob.shape[0], -1)
    if bins.shape != prob.shape[:2]:
        raise ValueError(f"bins {tuple(bins.shape)} do not match prob {tuple(prob.shape)}")
    return torch.einsum("bnhw,bn->bhw", prob, bins).unsqueeze(1)


def _check_bins_and_temperature(num_bins: int, temperature: float) -> None:
    if not isinstance(num_bins, int) or isinstance(num_bins, bool) or num_bins < 2:
        raise ValueError(f"bins must be an integer >= 2, got {num_bins!r}")
    if not (0.0 < float(temperature) <= 1.0):
        raise ValueError(f"temperature (tau) must lie in (0, 1], got {temperature!r}")


class DiscretizationHead(nn.Module):
    """Base class: ``forward(features (B, C, H, W)) -> HeadOutput``."""

    #: Number of bins, ``None`` for the continuous head.
    num_bins: int | None = None

    @property
    def is_discrete(self) -> bool:
        return self.num_bins is not None

    def forward(self, features: Tensor) -> HeadOutput:  # pragma: no cover - interface
        raise NotImplementedError


class ProbabilityEstimator(nn.Module):
    """Probability estimator (paper Sec. 3.2, Eqs. 4 and 11): conv → N logits → softmax(Y / τ).

    The convolution is a reflection-padded 3×3 like Monodepth2's ``dispconv``. The temperature is
    folded into the convolution (``softmax(conv_{w/τ, b/τ}(X))``), which is the same function and the
    same gradients as dividing the logits, without a second ``(B, N, H, W)`` tensor; for τ a power of
    two (the default 0.5) the values are bit-identical too.
    """

    def __init__(self, in_channels: int, num_bins: int, temperature: float = 1.0):
        super().__init__()
        self.logits = Conv3x3(in_channels, num_bins)
        self.temperature = float(temperature)

    def forward(self, features: Tensor) -> Tensor:
        """``(B, C, H, W)`` → probabilities ``(B, N, H, W)``."""
        conv = self.logits.conv
        inv_tau = 1.0 / self.temperature
        if inv_tau == 1.0:
            logits = self.logits(features)
        else:
            logits = F.conv2d(self.logits.pad(features), conv.weight * inv_tau, conv.bias * inv_tau)
        if logits.is_contiguous(memory_format=torch.channels_last) and not logits.is_contiguous():
            # channels-last (the inference copy): the bins are the innermost dimension, where a
            # softmax is 3x faster than over a strided dim 1; same values, a (B, N, H, W) view
            return torch.softmax(logits.permute(0, 2, 3, 1), dim=-1).permute(0, 3, 1, 2)
        return torch.softmax(logits, dim=1)


class DiscreteHead(DiscretizationHead):
    """A discrete head with *fixed* bins (UD, SID): probability estimator + soft-argmax.

    Subclasses supply the bins through :meth:`make_bins`; they are a buffer (saved with the model,
    moved with it between devices) of shape ``(N,)`` and are returned expanded to ``(B, N)``.
    """

    def __init__(self, in_channels: int, num_bins: int = 32, temperature: float = 1.0):
        super().__init__()
        _check_bins_and_temperature(num_bins, temperature)
        self.num_bins = int(num_bins)
        self.temperature = float(temperature)
        self.prob = ProbabilityEstimator(in_channels, num_bins, temperature)
        self.register_buffer("bin_values", self.make_bins().to(torch.float32), persistent=True)

    def make_bins(self) -> Tensor:  # pragma: no cover - interface
        raise NotImplementedError

    def forward(self, features: Tensor) -> HeadOutput:
        prob = self.prob(features)
        bins = self.bin_values.to(prob.dtype).expand(prob.shape[0], -1)
        return HeadOutput(disp=soft_argmax(prob, bins), prob=prob, bins=bins)


def bin_positions(num_bins: int, endpoints: str) -> Tensor:
    """Positions ``tₙ ∈ [0, 1]`` of N representative values, float64 ``(N,)``.

    ``"inclusive"`` (default for UD/SID): ``tₙ = (n − 1)/(N − 1)`` — the first and last bins sit at the
    ends of the range, which is then exactly the continuous head's range. ``"upper"``: ``tₙ = n/N`` —
    the values ADDV produces when all its widths are equal (cumulative sum of equal widths divided by
    the max), i.e. UD as the special case of ADDV the paper describes. ``"center"``: ``(n − ½)/N``.
    """
    n = torch.arange(1, num_bins + 1, dtype=torch.float64)
    if endpoints == "inclusive":
        return (n - 1) / (num_bins - 1)
    if endpoints == "upper":
        return n / num_bins
    if endpoints == "center":
        return (n - 0.5) / num_bins
    raise ValueError(f"endpoints must be 'inclusive', 'upper' or 'center', got {endpoints!r}")
