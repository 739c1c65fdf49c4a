"""Sparsification: how well an uncertainty map ranks a depth prediction's errors (AUSE, AURG).

The protocol of Poggi et al., *On the uncertainty of self-supervised monocular depth estimation*
(CVPR 2020; ``compute_aucs`` in mattpoggi/mono-uncertainty's ``evaluate.py``), per image, on the
Eigen-masked valid pixels after the same scaling as the depth metrics:

- the pixel errors of three metrics: AbsRel ``|gt − pred| / gt``, RMSE (squared error, the curve
  takes the root of its mean) and δ<1.25 as the outlier share ``max(gt/pred, pred/gt) ≥ 1.25``;
- 50 steps ``q = 0, 2, …, 98`` (%): step ``q`` keeps the pixels with ``−u ≥ percentile(−u, q)``
  (NumPy's default, linear percentile) — it removes the ``q`` % most uncertain — and evaluates the
  metric on them; the curve is closed with a 0 at 100 %;
- the *oracle* curve ranks the pixels by their own error for that metric; the *random* curve is the
  full image's value at every step;
- ``AUSE = ∫ sparsification − ∫ oracle`` and ``AURG = random − ∫ sparsification``, trapezoids over
  ``x = 0, 0.02, …, 1``. Lower AUSE is better (0: ranks as the error does); positive AURG beats a
  random ranking. Dataset figures are means over images.

Each curve is computed from one sort of the pixels: the kept set of step ``q`` is a suffix of the
sorted order (``x ≥ t`` ⇔ index ≥ ``searchsorted(sorted x, t, "left")``), so every step's metric is
a suffix sum — the same sets as Poggi's boolean masks, in O(n log n) instead of O(50 n); the
thresholds are NumPy's percentiles read off the sorted values (:func:`percentile_of_sorted`), and
one sort per source serves the three metrics.

:class:`SparsificationMetric` accumulates the per-image AUSE/AURG and curves of several uncertainty
sources as sums with a count (torchmetrics states reduced with ``sum``), so DDP evaluation gives the
single-process numbers.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np
import torch
from torch import Tensor
from torchmetrics import Metric

#: The metrics whose errors the uncertainty should rank (Poggi's ``uncertainty_metrics``).
UNCERTAINTY_METRICS = ("abs_rel", "rmse", "a1")
INTERVALS = 50
#: The x of the curves — the removed fraction 0, 0.02, …, 1.
FRACTIONS = np.linspace(0.0, 1.0, INTERVALS + 1)
_QUANTS = np.array([100.0 / INTERVALS * t for t in range(INTERVALS)])


def pixel_errors(gt: np.ndarray, pred: np.ndarray) -> dict[str, np.ndarray]:
    """Per-pixel errors ``{metric: (n,)}`` (float64) whose suffix means make the curves."""
    gt, pred = np.asarray(gt, np.float64), np.asarray(pred, np.float64)
    return {"abs_rel": np.abs(gt - pred) / gt, "rmse": (gt - pred) ** 2, "a1": np.maximum(gt / pred, pred / gt)}


def percentile_of_sorted(x_sorted: np.ndarray, q: np.ndarray) -> np.ndarray:
    """``np.percentile(x, q)`` (the default ``linear`` method) from ``x`` already sorted, bit for bit:
    NumPy's virtual index ``(n − 1)·q/100``, its neighbours and its ``_lerp`` (which computes from
    the upper neighbour where the weight is ≥ 0.5), without the partition. ``x`` without NaN."""
    n = x_sorted.size
    virtual = (n - 1) * np.true_divide(q, 100)
    lower = np.floor(virtual)
    gamma = virtual - lower
    lower = lower.astype(np.intp)
    upper = np.minimum(lower + 1, n - 1)
    lower[virtual >= n - 1] = n - 1
    a, b = x_sorted[lower], x_sorted[upper]
    diff = b - a
    return np.where(gamma >= 0.5, b - diff * (1 - gamma), a + diff * gamma)


def _cuts(ranking: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(order, starts)``: pixels sorted by ``−ranking`` and where each step's kept suffix starts.

    The order among equal values does not matter (a step keeps every pixel ``≥`` its threshold, a
    suffix of any sorted order), so NumPy's fastest sort serves."""
    x = -np.asarray(ranking, np.float64)
    order = np.argsort(x)
    x_sorted = x[order]
    cut = np.percentile(x, _QUANTS) if np.isnan(x_sorted[-1]) else percentile_of_sorted(x_sorted, _QUANTS)
    return order, np.searchsorted(x_sorted, cut, side="left")


def _curve_values(errors: np.ndarray, metric: str) -> np.ndarray:
    """What a curve averages over the kept pixels: the error itself, or for ``a1`` the outlier indicator."""
    if metric not in UNCERTAINTY_METRICS:
        raise ValueError(f"metric must be one of {UNCERTAINTY_METRICS}, got {metric!r}")
    e = np.asarray(errors, np.float64)
    return (e >= 1.25).astype(np.float64) if metric == "a1" else e


def _curves(order: np.ndarray, starts: np.ndarray, values: np.ndarray, metrics: Sequence[str]) -> np.ndarray:
    """``(M, 51)``: each row's mean over every step's kept suffix of ``order`` (RMSE: its root), closed with 0.

    The suffix sums come from the sums between consecutive starts (``np.add.reduceat``; an empty
    segment, where ties make two starts equal, counts 0) accumulated from the end."""
    seg = np.stack([np.add.reduceat(row[order], starts) for row in values])  # one 1-D gather per row, not values[:, order]'s 2-D one
    seg[:, np.append(starts[1:] == starts[:-1], False)] = 0.0
    means = np.cumsum(seg[:, ::-1], axis=1)[:, ::-1] / (values.shape[1] - starts)
    for k, m in enumerate(metrics):
        if m == "rmse":
            means[k] = np.sqrt(means[k])
    return np.concatenate([means, np.zeros((len(metrics), 1))], axis=1)


def curve(ranking: np.ndarray, errors: np.ndarray, metric: str) -> np.ndarray:
    """The sparsification curve ``(51,)`` of ``metric`` when pixels are removed in decreasing order
    of ``ranking`` (an uncertainty: larger = removed first), closed with 0."""
    return _curves(*_cuts(ranking), _curve_values(errors, metric)[None], (metric,))[0]


def trapezoid(y: np.ndarray, x: np.ndarray = FRACTIONS) -> float:
    """``np.trapz(y, x)`` (NumPy's formula; the name moved between NumPy versions)."""
    return float((np.diff(x) * (y[1:] + y[:-1]) / 2.0).sum())


def image_curves(gt: np.ndarray, pred: np.ndarray, uncertainties: Mapping[str, np.ndarray]) -> tuple[dict[str, np.ndarray], np.ndarray, np.ndarray]:
    """One image's curves from its valid pixels ``(n,)``: ``({source: (M, 51)}, oracle (M, 51),
    random (M,))``, metrics in :data:`UNCERTAINTY_METRICS` order. One sort per source and one per
    metric's oracle."""
    errors = pixel_errors(gt, pred)
    values = np.stack([_curve_values(errors[m], m) for m in UNCERTAINTY_METRICS])
    oracle = np.concatenate([_curves(*_cuts(errors[m]), values[k : k + 1], (m,)) for k, m in enumerate(UNCERTAINTY_METRICS)])
    curves = {name: _curves(*_cuts(u), values, UNCERTAINTY_METRICS) for name, u in uncertainties.items()}
    return curves, oracle, oracle[:, 0].copy()  # step 0 keeps every pixel: the full image's value


def scores(curve_: np.ndarray, oracle: np.ndarray, random: np.ndarray) -> np.ndarray:
    """``(M, 2)``: AUSE and AURG per metric from one source's curves."""
    area = np.array([trapezoid(c) for c in curve_])
    return np.stack([area - np.array([trapezoid(o) for o in oracle]), random - area], axis=1)


def image_sparsification(gt: np.ndarray, pred: np.ndarray, uncertainty: np.ndarray) -> dict[str, dict[str, np.ndarray | float]]:
    """One source on one image: ``{metric: {"ause", "aurg", "curve" (51,), "oracle" (51,), "random"}}``."""
    curves, oracle, random = image_curves(gt, pred, {"u": uncertainty})
    result = scores(curves["u"], oracle, random)
    return {m: {"ause": float(result[k, 0]), "aurg": float(result[k, 1]), "curve": curves["u"][k], "oracle": oracle[k], "random": float(random[k])}
            for k, m in enumerate(UNCERTAINTY_METRICS)}


class SparsificationMetric(Metric):
    """AUSE/AURG of several uncertainty sources, summed per image (DDP-safe).

    ``update(gts, preds, uncertainties, indices)`` takes one entry per image: the valid pixels
    ``(n,)`` of the ground truth and the scaled prediction (as the Eigen protocol keeps them) and
    ``{source: (n,)}``. ``compute()`` → ``{"ause_<metric>/<source>": …, "aurg_<metric>/<source>": …}``;
    :meth:`curves` → the mean curves for the pictures; :meth:`per_image` → the rows per image.
    """

    full_state_update = False
    higher_is_better = None

    def __init__(self, sources: Sequence[str], per_image: bool = False, **kwargs):
        super().__init__(**kwargs)
        if not sources:
            raise ValueError("SparsificationMetric needs at least one uncertainty source")
        self.sources = tuple(sources)
        S, M, P = len(self.sources), len(UNCERTAINTY_METRICS), INTERVALS + 1
        self.keep_per_image = per_image
        if per_image:
            self.add_state("image_index", default=[], dist_reduce_fx="cat")
            self.add_state("image_scores", default=[], dist_reduce_fx="cat")  # (1, S, M, 2): AUSE, AURG
        self.add_state("score_sum", default=torch.zeros(S, M, 2, dtype=torch.float64), dist_reduce_fx="sum")
        self.add_state("curve_sum", default=torch.zeros(S, M, P, dtype=torch.float64), dist_reduce_fx="sum")
        self.add_state("oracle_sum", default=torch.zeros(M, P, dtype=torch.float64), dist_reduce_fx="sum")
        self.add_state("random_sum", default=torch.zeros(M, dtype=torch.float64), dist_reduce_fx="sum")
        self.add_state("count", default=torch.zeros((), dtype=torch.float64), dist_reduce_fx="sum")

    def update(self, gts: Sequence, preds: Sequence, uncertainties: Sequence[Mapping[str, object]], indices: Sequence[int] | None = None) -> None:
        indices = list(indices) if indices is not None else [-1] * len(gts)
        device = self.score_sum.device
        for gt, pred, unc, image in zip(gts, preds, uncertainties, indices):
            curves, oracle, random = image_curves(_numpy(gt), _numpy(pred), {name: _numpy(unc[name]) for name in self.sources})
            per_source = torch.from_numpy(np.stack([scores(curves[name], oracle, random) for name in self.sources])).to(device)
            self.score_sum += per_source
            self.curve_sum += torch.from_numpy(np.stack([curves[name] for name in self.sources])).to(device)
            self.oracle_sum += torch.from_numpy(oracle).to(device)
            self.random_sum += torch.from_numpy(random).to(device)
            self.count += 1
            if self.keep_per_image:
                self.image_index.append(torch.as_tensor([int(image)], device=device))
                self.image_scores.append(per_source[None])

    def compute(self) -> dict[str, Tensor]:
        mean = self.score_sum / self.count.clamp_min(1)
        return {f"{kind}_{m}/{src}": mean[s, k, j] for s, src in enumerate(self.sources) for k, m in enumerate(UNCERTAINTY_METRICS)
                for j, kind in enumerate(("ause", "aurg"))}

    def curves(self) -> dict[str, np.ndarray]:
        """Mean curves: ``{"x": (51,), "<source>": (M, 51), "oracle": (M, 51), "random": (M,)}``,
        metrics in :data:`UNCERTAINTY_METRICS` order (after :meth:`compute`'s synchronisation)."""
        with self.sync_context(should_sync=self._synchronise()):
            n = float(self.count.clamp_min(1))
            out: dict[str, np.ndarray] = {"x": FRACTIONS.copy(), "oracle": (self.oracle_sum / n).cpu().numpy(), "random": (self.random_sum / n).cpu().numpy()}
            for s, src in enumerate(self.sources):
                out[src] = (self.curve_sum[s] / n).cpu().numpy()
        return out

    def _synchronise(self) -> bool:
        """Whether the states must be gathered from the other processes first (DDP, not yet synced)."""
        return torch.distributed.is_available() and torch.distributed.is_initialized() and torch.distributed.get_world_size() > 1 and not self._is_synced

    def per_image(self) -> tuple[Tensor, Tensor]:
        """``(indices (K,), scores (K, S, M, 2))`` sorted by index (``per_image=True``)."""
        if not self.keep_per_image:
            raise RuntimeError("SparsificationMetric(per_image=True) keeps the per-image rows")
        with self.sync_context(should_sync=self._synchronise()):
            index, scores = self.image_index, self.image_scores
            if isinstance(index, list):
                if not index:
                    return torch.zeros(0, dtype=torch.long), torch.zeros(0, len(self.sources), len(UNCERTAINTY_METRICS), 2, dtype=torch.float64)
                index, scores = torch.cat(index), torch.cat(scores)
            order = index.argsort()
            return index[order].cpu(), scores[order].cpu()


def _numpy(x) -> np.ndarray:
    return x.detach().cpu().double().numpy() if isinstance(x, Tensor) else np.asarray(x, np.float64)
