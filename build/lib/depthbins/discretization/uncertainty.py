"""Per-pixel uncertainty from a probability volume (the paper's future work).

``entropy`` is 0 for one-hot volumes and ``log N`` (its maximum) for uniform ones; ``std`` is the
standard deviation of the bins under the per-pixel distribution, in normalised disparity.
"""

from __future__ import annotations

import torch
from torch import Tensor


def entropy(prob: Tensor, eps: float = 1e-12) -> Tensor:
    """``(B, N, H, W)`` → ``(B, 1, H, W)``: ``−Σₙ Pₙ log Pₙ`` (nats)."""
    return -(prob * torch.log(prob.clamp_min(eps))).sum(1, keepdim=True)


def bin_std(prob: Tensor, bins: Tensor) -> Tensor:
    """``(B, N, H, W)``, bins ``(B, N)`` → ``(B, 1, H, W)``: ``sqrt(Σₙ Pₙ (bₙ − d)²)``, d the soft-argmax."""
    b = bins[:, :, None, None]
    mean = (prob * b).sum(1, keepdim=True)
    return ((prob * (b - mean) ** 2).sum(1, keepdim=True)).clamp_min(0).sqrt()
