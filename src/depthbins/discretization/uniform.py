"""UD: fixed, uniformly spaced representative values."""

from __future__ import annotations

import torch
from torch import Tensor

from depthbins.discretization.base import FixedBinsHead, bin_positions
from depthbins.geometry.disparity import DepthRange


def ud_bins(num_bins: int, space: str = "disparity", endpoints: str = "inclusive", depth_range: DepthRange | None = None) -> Tensor:
    """Uniform representative values, returned in normalised disparity ``(N,)`` float64.

    ``space="disparity"`` (default): uniform in normalised (equivalently, scaled) disparity — the
    space the volume is a *disparity* volume in, and the space of the continuous head. With
    ``endpoints="inclusive"`` the values are ``linspace(0, 1, N)``.

    ``space="depth"``: uniform in metric depth over the network's ``depth_range`` (required; DORN's
    UD), converted to that range's normalised disparity (:func:`~depthbins.geometry.disparity.disp_to_depth`),
    so each bin decodes to the metres it names — nearly all values then crowd at small disparity.

    The paper does not say which space its UD used; disparity is the default because the paper calls
    its volume a disparity volume and ADDV with equal widths reduces to it (``endpoints="upper"``).
    """
    t = bin_positions(num_bins, endpoints)
    if space == "disparity":
        return t
    if space == "depth":
        if depth_range is None:
            raise ValueError("UD with space=depth places its bins in metres: it needs the network's depth_range")
        depth = depth_range.max_depth + (depth_range.min_depth - depth_range.max_depth) * t
        return depth_range.to_disp(depth)  # into the network's normalised disparity
    raise ValueError(f"UD space must be 'disparity' or 'depth', got {space!r}")


class UniformHead(FixedBinsHead):
    """UD head: probability estimator over fixed :func:`ud_bins` + soft-argmax.

    ``depth_range``: the network's (:class:`~depthbins.networks.depth_net.DepthNet` passes its own; needed by
    ``space="depth"`` only). ``min_depth`` / ``max_depth`` are accepted only to read older configs,
    and must equal the range.
    """

    needs_depth_range = True

    def __init__(self, in_channels: int, num_bins: int = 32, temperature: float = 0.5, space: str = "disparity", endpoints: str = "inclusive",
                 logits_init: str = "default", depth_range: DepthRange | None = None, min_depth: float | None = None, max_depth: float | None = None,
                 logits_kernel: int = 3):
        self._space, self._endpoints = space, endpoints
        super().__init__(in_channels, num_bins, temperature, logits_init, depth_range, min_depth, max_depth, range_required=space == "depth",
                         logits_kernel=logits_kernel)

    def make_bins(self) -> Tensor:
        return ud_bins(self.num_bins, self._space, self._endpoints, self.depth_range).to(torch.float32)
