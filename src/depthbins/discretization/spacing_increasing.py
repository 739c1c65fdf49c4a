"""SID: fixed representative values uniform in log space (DORN's spacing-increasing discretisation)."""

from __future__ import annotations

import math

import torch
from torch import Tensor

from depthbins.discretization.base import FixedBinsHead, bin_positions
from depthbins.geometry.disparity import DepthRange


def sid_bins(num_bins: int, depth_range: DepthRange, endpoints: str = "inclusive") -> Tensor:
    """Log-uniform representative values, returned in normalised disparity ``(N,)`` float64.

    DORN places its thresholds uniformly in ``log depth`` between α and β. Log-uniform in depth is the
    same set as log-uniform in (scaled) disparity, because ``log(1/d) = −log d``, so SID needs no
    choice of space: the depths ``dₙ = max_depth · (min_depth / max_depth)^tₙ`` over the network's
    range are converted to normalised disparity with that range's inverse of
    :func:`~depthbins.geometry.disparity.disp_to_depth`, so each bin decodes to the metres it names. With
    ``endpoints="inclusive"`` the first value is exactly 0 and the last exactly 1, like UD. Widths
    grow with depth (shrink with disparity ordering reversed): fine bins far away in metres, coarse
    bins near.
    """
    t = bin_positions(num_bins, endpoints)
    depth = depth_range.max_depth * torch.exp(t * math.log(depth_range.min_depth / depth_range.max_depth))
    disp = depth_range.to_disp(depth)
    if endpoints == "inclusive":
        disp[0], disp[-1] = 0.0, 1.0  # exact ends despite exp/log round-off
    return disp


class SpacingIncreasingHead(FixedBinsHead):
    """SID head: probability estimator over fixed :func:`sid_bins` + soft-argmax.

    ``depth_range``: the network's (:class:`~depthbins.networks.depth_net.DepthNet` passes its own; a head
    built by hand must be given one). ``min_depth`` / ``max_depth`` are accepted only to read older
    configs, and must equal the range.
    """

    needs_depth_range = True

    def __init__(self, in_channels: int, num_bins: int = 32, temperature: float = 0.5, endpoints: str = "inclusive", logits_init: str = "default",
                 depth_range: DepthRange | None = None, min_depth: float | None = None, max_depth: float | None = None, logits_kernel: int = 3):
        self._endpoints = endpoints
        super().__init__(in_channels, num_bins, temperature, logits_init, depth_range, min_depth, max_depth, logits_kernel=logits_kernel)

    def make_bins(self) -> Tensor:
        return sid_bins(self.num_bins, self.depth_range, self._endpoints).to(torch.float32)
