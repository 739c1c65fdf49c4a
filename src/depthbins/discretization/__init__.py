"""Output heads of the depth decoder: one module per discretisation strategy.

=================  ====================================================  =====================
strategy           module                                                paper
=================  ====================================================  =====================
``continuous``     :mod:`~depthbins.discretization.continuous`           Monodepth2 baseline
``ud``             :mod:`~depthbins.discretization.uniform`              UD (Table 1)
``sid``            :mod:`~depthbins.discretization.spacing_increasing`   SID (Table 1)
``addv``           :mod:`~depthbins.discretization.adaptive`             ADDV, Sec. 3.2, Eq. 11
``per_pixel``      :mod:`~depthbins.discretization.per_pixel`            bins placed per pixel
=================  ====================================================  =====================

All heads map decoder features ``(B, C, H, W)`` to a :class:`~depthbins.discretization.base.HeadOutput` whose ``disp`` is the
normalised disparity in ``[0, 1]`` (fed to :func:`~depthbins.geometry.disparity.disp_to_depth`).
"""

from depthbins.discretization.adaptive import AdaptiveBinsHead
from depthbins.discretization.base import DiscretizationHead, FixedBinsHead, HeadOutput, VolumeHead, soft_argmax
from depthbins.discretization.continuous import ContinuousHead
from depthbins.discretization.per_pixel import PerPixelBinsHead
from depthbins.discretization.spacing_increasing import SpacingIncreasingHead, sid_bins
from depthbins.discretization.uniform import UniformHead, ud_bins

#: Strategy name → head class (for configs and error messages).
STRATEGIES = {
    "continuous": ContinuousHead,
    "ud": UniformHead,
    "sid": SpacingIncreasingHead,
    "addv": AdaptiveBinsHead,
    "per_pixel": PerPixelBinsHead,
}

__all__ = ["AdaptiveBinsHead", "ContinuousHead", "DiscretizationHead", "FixedBinsHead", "HeadOutput", "PerPixelBinsHead",
           "SpacingIncreasingHead", "STRATEGIES", "UniformHead", "VolumeHead", "sid_bins", "soft_argmax", "ud_bins"]
