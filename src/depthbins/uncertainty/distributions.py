"""The distributions over depth that an uncertainty source stands for (what calibration scores,
:mod:`depthbins.metrics.calibration`): a Laplacian or a Gaussian over the scaled disparity per pixel,
or the probability volume over its bins' depths. Built by the sources
(:mod:`depthbins.uncertainty.sources`), at the network's resolution."""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
from torch import Tensor


@dataclass
class Laplace:
    """A Laplacian over scaled disparity per pixel: ``mean``, ``scale`` ``(B, 1, h, w)``."""

    mean: Tensor
    scale: Tensor

    def half_width(self, p: float) -> float:
        """The central ``p`` interval is ``mean ± q·scale`` with this ``q``."""
        return -math.log(1.0 - p)

    def nll_disp(self, d: Tensor, mean: Tensor, scale: Tensor) -> Tensor:
        """``−log p(d)`` per pixel for disparities ``d`` and this distribution's ``mean``, ``scale`` there."""
        return torch.log(2 * scale) + (d - mean).abs() / scale


@dataclass
class Gaussian:
    """A Gaussian over scaled disparity per pixel: ``mean``, ``scale`` (its standard deviation) ``(B, 1, h, w)``."""

    mean: Tensor
    scale: Tensor

    def half_width(self, p: float) -> float:
        """The central ``p`` interval is ``mean ± q·scale`` with this ``q`` (``√2 erfinv(p)``)."""
        return math.sqrt(2.0) * torch.special.erfinv(torch.tensor(p, dtype=torch.float64)).item()

    def nll_disp(self, d: Tensor, mean: Tensor, scale: Tensor) -> Tensor:
        """``−log p(d)`` per pixel for disparities ``d`` and this distribution's ``mean``, ``scale`` there."""
        return 0.5 * torch.log(2 * math.pi * scale**2) + (d - mean) ** 2 / (2 * scale**2)


@dataclass
class BinVolume:
    """The probability volume ``prob (B, N, h, w)`` over bin depths ``depths`` — ``(B, N)`` per image
    or ``(B, N, h, w)`` per pixel — in the network's depth units."""

    prob: Tensor
    depths: Tensor


Distribution = Laplace | Gaussian | BinVolume
