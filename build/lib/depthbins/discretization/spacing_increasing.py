"""SID: fixed representative values uniform in log space (DORN's spacing-increasing discretisation)."""

from __future__ import annotations

import math

import torch
from torch import Tensor

from depthbins.discretization.base import FixedBinsHead, bin_positions
from depthbins.geometry.disparity import NET_MAX_DEPTH, NET_MIN_DEPTH, depth_to_disp


def sid_bins(
    num_bins: int,
    endpoints: str = "inclusive",
    min_depth: float = NET_MIN_DEPTH,
    max_depth: float = NET_MAX_DEPTH,
) -> Tensor:
    """Log-uniform representative values, returned in normalised disparity ``(N,)`` float64.

    DORN places its thresholds uniformly in ``log depth`` between α and β. Log-uniform in depth is the
    same set as log-uniform in (scaled) disparity, because ``log(1/d) = −log d``, so SID needs no
    choice of space: the depths ``dₙ = max_depth · (min_depth / max_depth)^tₙ`` are converted to
    normalised disparity with the inverse of :func:`~depthbins.geometry.disp_to_depth`. The range
    defaults to disp_to_depth's own [0.1 m, 100 m], so with ``endpoints="inclusive"`` the first value is
    exactly 0 and the last exactly 1, like UD. Widths grow with depth (shrink with disparity ordering
    reversed): fine bins far away in metres, coarse bins near.
    """
    if not (0 < min_depth < max_depth):
        raise ValueError(f"SID needs 0 < min_depth < max_depth, got {min_depth}, {max_depth}")
    t = bin_positions(num_bins, endpoints)
    depth = max_depth * torch.exp(t * math.log(min_depth / max_depth))
    disp = depth_to_disp(depth, NET_MIN_DEPTH, NET_MAX_DEPTH)
    if endpoints == "inclusive" and (min_depth, max_depth) == (NET_MIN_DEPTH, NET_MAX_DEPTH):
        disp[0], disp[-1] = 0.0, 1.0  # exact ends despite exp/log round-off
    return disp


class SpacingIncreasingHead(FixedBinsHead):
    """SID head: probability estimator over fixed :func:`sid_bins` + soft-argmax."""

    def __init__(
        self,
        in_channels: int,
        num_bins: int = 32,
        temperature: float = 1.0,
        endpoints: str = "inclusive",
        min_depth: float = NET_MIN_DEPTH,
        max_depth: float = NET_MAX_DEPTH,
        logits_init: str = "default",
    ):
        self._bins_args = dict(endpoints=endpoints, min_depth=min_depth, max_depth=max_depth)
        super().__init__(in_channels, num_bins, temperature, logits_init)

    def make_bins(self) -> Tensor:
        return sid_bins(self.num_bins, **self._bins_args).to(torch.float32)
