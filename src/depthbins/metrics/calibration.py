"""Calibration in metres: do a source's intervals hold the ground truth as often as they claim?

Sparsification (:mod:`~depthbins.metrics.sparsification`) asks whether a source *ranks* the errors;
calibration asks whether a spread means what it says. For a source that is a distribution over depth,
after the evaluation's scaling (median or metric), at every valid ground-truth pixel:

- **coverage** at level ``p``: the share of ground-truth pixels inside the distribution's central
  ``p`` interval, for ``p`` in :data:`LEVELS` (50 / 80 / 95 % printed; all of them draw the
  reliability diagram, nominal against observed);
- **NLL**: the mean negative log-likelihood of the ground truth, ``−log p(z_gt)`` with ``p`` a
  density per metre.

The distributions:

- :class:`~depthbins.uncertainty.distributions.BinVolume`: the probability volume itself, a discrete distribution over the bins' depths
  (the ``depth_std`` source). Its central interval runs between its ``(1 − p)/2`` and ``(1 + p)/2``
  quantiles (the smallest bin depth whose cumulative probability reaches each); a volume that is a
  delta at the ground truth covers it at every level. Its density spreads each bin's mass evenly over
  the bin's cell, the depths between the midpoints to its neighbours (the outer cells as wide as
  their inner halves). Every density is floored at :data:`DENSITY_FLOOR` per metre (the NLL capped
  at ``−log`` of it, 13.8 nats): a zero spread — one ensemble member, dropout 0 — or a ground truth
  outside every cell counts as that floor, not as an infinity that would swamp the mean.
- :class:`~depthbins.uncertainty.distributions.Laplace` / :class:`~depthbins.uncertainty.distributions.Gaussian` in scaled disparity ``d`` (σ of ``log`` / ``self``; the
  spread of ``drop``, ``boot``, ``snap``): depth is ``z = f / d``, monotone, so the interval in
  disparity maps to one in depth with the same coverage, and the density in metres is the
  disparity's times ``|∂d/∂z| = f / z²``.

``f`` is the factor evaluation applies to the network's depth (the per-image median ratio times
``scale_factor``, or ``scale_factor`` alone without median scaling). Each ground-truth pixel reads the
distribution at its nearest network pixel (the network's resolution: the volume is not resized to
the ground truth's); the evaluation's 1e-3–80 m clamp of the prediction does not apply here.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import torch
from torch import Tensor
from torchmetrics import Metric

from depthbins.uncertainty.distributions import BinVolume, Distribution, Gaussian, Laplace

__all__ = ["BinVolume", "CalibrationMetric", "Distribution", "Gaussian", "LEVELS", "Laplace", "REPORTED", "level_name", "nearest_pixels", "score_pixels"]

#: central-interval probabilities scored (the reliability diagram's x axis)
LEVELS = (0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9, 0.95)
#: the levels ``depthbins-eval`` prints
REPORTED = (0.5, 0.8, 0.95)
#: the least density any distribution is given, per metre (the NLL's cap)
DENSITY_FLOOR = 1e-6
_RTOL = 1e-6  # a bound equal to the ground truth to float round-off covers it


def nearest_pixels(index: Tensor, gt_size: tuple[int, int], net_size: tuple[int, int]) -> tuple[Tensor, Tensor]:
    """Rows and columns ``(K,)`` of the network pixel nearest to each ground-truth pixel of the flat
    row-major ``index (K,)`` in an ``(H, W)`` map (pixel centres aligned, as a bilinear resize)."""
    H, W = gt_size
    h, w = net_size
    rows, cols = index // W, index % W
    ys = ((rows.double() + 0.5) * h / H).floor().long().clamp_(0, h - 1)
    xs = ((cols.double() + 0.5) * w / W).floor().long().clamp_(0, w - 1)
    return ys, xs


def score_pixels(dist: Distribution, b: int, ys: Tensor, xs: Tensor, gt: Tensor, factor: float,
                 levels: Sequence[float] = LEVELS) -> tuple[Tensor, Tensor]:
    """For image ``b`` of ``dist``, the ground truth ``gt (K,)`` metres at network pixels ``ys, xs``
    and the evaluation's depth factor ``f``: ``(covered (L,) counts, nll (K,))``, float64."""
    gt = gt.double()
    if isinstance(dist, BinVolume):
        prob = dist.prob[b].double()[:, ys, xs].T  # (K, N)
        depths = dist.depths[b].double()
        depths = (depths[:, None].expand(-1, len(ys)) if depths.dim() == 1 else depths[:, ys, xs]).T * factor
        return _volume_scores(prob, depths, gt, levels)
    mean = dist.mean[b, 0].double()[ys, xs]
    scale = dist.scale[b, 0].double()[ys, xs].clamp_min(1e-12)
    d = factor / gt  # the ground truth in the network's scaled disparity
    covered = torch.stack([((d - mean).abs() <= dist.half_width(p) * scale * (1 + _RTOL)).sum() for p in levels]).double()
    nll = dist.nll_disp(d, mean, scale) - torch.log(factor / gt**2)
    return covered, nll.clamp_max(-math.log(DENSITY_FLOOR))


def _volume_scores(prob: Tensor, depths: Tensor, gt: Tensor, levels: Sequence[float]) -> tuple[Tensor, Tensor]:
    depths, order = depths.sort(1)
    prob = prob.gather(1, order)
    prob = prob / prob.sum(1, keepdim=True).clamp_min(1e-300)
    cdf = prob.cumsum(1)
    tol = gt.abs() * _RTOL
    covered = []
    for p in levels:
        lo = _quantile(cdf, depths, (1 - p) / 2)
        hi = _quantile(cdf, depths, (1 + p) / 2)
        covered.append(((gt >= lo - tol) & (gt <= hi + tol)).sum())
    # the histogram density: each bin's mass spread over its cell
    mid = (depths[:, 1:] + depths[:, :-1]) / 2
    first = depths[:, :1] - (mid[:, :1] - depths[:, :1]) if depths.shape[1] > 1 else depths[:, :1] - 0.5
    last = depths[:, -1:] + (depths[:, -1:] - mid[:, -1:]) if depths.shape[1] > 1 else depths[:, -1:] + 0.5
    edges = torch.cat([first, mid, last], 1)  # (K, N + 1)
    cell = (torch.searchsorted(edges.contiguous(), gt[:, None].contiguous(), right=True) - 1).squeeze(1)
    inside = (cell >= 0) & (cell < depths.shape[1])
    cell = cell.clamp(0, depths.shape[1] - 1)
    width = (edges.gather(1, cell[:, None] + 1) - edges.gather(1, cell[:, None])).squeeze(1).clamp_min(1e-12)
    density = torch.where(inside, prob.gather(1, cell[:, None]).squeeze(1) / width, torch.zeros_like(gt))
    return torch.stack(covered).double(), -torch.log(density.clamp_min(DENSITY_FLOOR))


def _quantile(cdf: Tensor, values: Tensor, alpha: float) -> Tensor:
    """The smallest value whose cumulative probability reaches ``alpha`` (to round-off), per row."""
    k = (cdf >= alpha - 1e-9).double().argmax(1, keepdim=True)
    return values.gather(1, k).squeeze(1)


class CalibrationMetric(Metric):
    """Coverage at :data:`LEVELS` and mean NLL per source, pooled over every valid ground-truth pixel
    (sums and a count: DDP-safe). ``update(source, dist, b, ys, xs, gt, factor)`` per image;
    ``compute()`` → ``{"cover50/<source>": share, …, "nll/<source>": nats}``."""

    full_state_update = False
    higher_is_better = None

    def __init__(self, sources: Sequence[str], levels: Sequence[float] = LEVELS, **kwargs):
        super().__init__(**kwargs)
        self.sources, self.levels = tuple(sources), tuple(levels)
        S, L = len(self.sources), len(self.levels)
        self.add_state("covered", default=torch.zeros(S, L, dtype=torch.float64), dist_reduce_fx="sum")
        self.add_state("nll_sum", default=torch.zeros(S, dtype=torch.float64), dist_reduce_fx="sum")
        self.add_state("pixels", default=torch.zeros(S, dtype=torch.float64), dist_reduce_fx="sum")

    def update(self, source: str, dist: Distribution, b: int, ys: Tensor, xs: Tensor, gt: Tensor, factor: float) -> None:
        i = self.sources.index(source)
        covered, nll = score_pixels(dist, b, ys, xs, gt, float(factor), self.levels)
        self.covered[i] += covered.to(self.covered.device)
        self.nll_sum[i] += nll.sum().to(self.nll_sum.device)
        self.pixels[i] += len(gt)

    def compute(self) -> dict[str, Tensor]:
        out = {}
        n = self.pixels.clamp_min(1)
        for i, source in enumerate(self.sources):
            for j, p in enumerate(self.levels):
                out[f"cover{level_name(p)}/{source}"] = self.covered[i, j] / n[i]
            out[f"nll/{source}"] = self.nll_sum[i] / n[i]
        return out


def level_name(p: float) -> str:
    """``0.5`` → ``"50"``, ``0.95`` → ``"95"``: the key of a coverage level."""
    return f"{round(p * 100):d}"
