"""UD: fixed, uniformly spaced representative values."""

from __future__ import annotations

import torch
from torch import Tensor

from depthbins.discretization.base import FixedBinsHead, bin_positions
from depthbins.geometry.disparity import NET_MAX_DEPTH, NET_MIN_DEPTH, depth_to_disp


def ud_bins(
    num_bins: int,
    space: str = "disparity",
    endpoints: str = "inclusive",
    min_depth: float = NET_MIN_DEPTH,
    max_depth: float = NET_MAX_DEPTH,
) -> Tensor:
    """Uniform representative values, returned in normalised disparity ``(N,)`` float64.

    ``space="disparity"`` (default): uniform in normalised (equivalently, scaled) disparity — the
    space the volume is a *disparity* volume in, and the space of the continuous head. With
    ``endpoints="inclusive"`` the values are ``linspace(0, 1, N)``.

    ``space="depth"``: uniform in metric depth between ``max_depth`` and ``min_depth`` (DORN's UD),
    converted to the normalised disparity of :func:`~depthbins.geometry.disp_to_depth` (whose range
    stays [0.1 m, 100 m]) — nearly all values then crowd at small disparity.

    The paper does not say which space its UD used; disparity is the default because the paper calls
    its volume a disparity volume and ADDV with equal widths reduces to it (``endpoints="upper"``).
    """
    t = bin_positions(num_bins, endpoints)
    if space == "disparity":
        return t
    if space == "depth":
        depth = max_depth + (min_depth - max_depth) * t
        return depth_to_disp(depth, NET_MIN_DEPTH, NET_MAX_DEPTH)  # into disp_to_depth's normalised space
    raise ValueError(f"UD space must be 'disparity' or 'depth', got {space!r}")


class UniformHead(FixedBinsHead):
    """UD head: probability estimator over fixed :func:`ud_bins` + soft-argmax."""

    def __init__(
        self,
        in_channels: int,
        num_bins: int = 32,
        temperature: float = 1.0,
        space: str = "disparity",
        endpoints: str = "inclusive",
        min_depth: float = NET_MIN_DEPTH,
        max_depth: float = NET_MAX_DEPTH,
        logits_init: str = "default",
    ):
        self._bins_args = dict(space=space, endpoints=endpoints, min_depth=min_depth, max_depth=max_depth)
        super().__init__(in_channels, num_bins, temperature, logits_init)

    def make_bins(self) -> Tensor:
        return ud_bins(self.num_bins, **self._bins_args).to(torch.float32)
