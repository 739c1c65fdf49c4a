"""Health of a head's output during training: numbers that show a stalled or collapsed model long
before the test metrics do.

For every head, on the normalised disparity ``d ∈ [0, 1]`` of scale 0:

- ``disp_spread``: the spread of ``d`` within each image relative to its mean (std / mean), averaged
  over the batch. A model that predicts one depth per image has ≈ 0; a trained one 0.2–1.
- ``pinned``: the share of pixels within :data:`PIN_EPS` of the range's floor (0, infinite depth) or
  ceiling (1, the nearest depth) — a saturated sigmoid or a volume on its end bin.

For discrete heads, on the volume ``P (B, N, H, W)``:

- ``max_prob``: the mean of ``maxₙ Pₙ`` (1/N for a uniform volume, 1 for one-hot);
- ``entropy``: the mean entropy divided by ``log N`` (1 uniform, 0 one-hot);
- ``occupancy_dev``: the total-variation distance of the mean occupancy from ``1/N`` per image,
  ``½ Σₙ |P̄ₙ − 1/N|`` (0 balanced, ``1 − 1/N`` all mass in one bin);
- ``top_bin_share``: the largest mean occupancy of one bin;
- ``bins_range`` (every discrete head; constant for UD/SID): ``b_N − b_1`` averaged over images.

All are plain floats, computed without gradients.
"""

from __future__ import annotations

import math

import torch
from torch import Tensor

#: How close to 0 or 1 a normalised disparity must be to count as pinned.
PIN_EPS = 1e-3


@torch.no_grad()
def disparity_health(disp: Tensor) -> dict[str, float]:
    """``disp_spread`` and ``pinned`` of a ``(B, 1, H, W)`` normalised disparity."""
    d = disp.detach().float().flatten(1)
    mean = d.mean(1)
    spread = (d.std(1, unbiased=False) / mean.clamp_min(1e-12)).mean()
    pinned = ((d < PIN_EPS) | (d > 1 - PIN_EPS)).float().mean()
    return {"disp_spread": float(spread), "pinned": float(pinned)}


@torch.no_grad()
def volume_health(prob: Tensor | None = None, bins: Tensor | None = None, sums: list[dict[str, Tensor]] | None = None) -> dict[str, float]:
    """Volume statistics of a ``(B, N, H, W)`` probability volume, or of ``sums``, the
    :func:`volume_sums` of consecutive chunks of one (the same figures, one chunk in memory at a time)."""
    sums = [volume_sums(prob)] if sums is None else sums
    total = {k: torch.cat([p[k] for p in sums]) for k in ("max_prob", "entropy", "occupancy")}
    B, N = total["occupancy"].shape
    pixels = int(sums[0]["pixels"])
    occupancy = total["occupancy"] / pixels  # (B, N)
    out = {
        "max_prob": float(total["max_prob"].sum() / (B * pixels)),
        "entropy": float(total["entropy"].sum() / (B * pixels) / math.log(N)),
        "occupancy_dev": float((0.5 * (occupancy - 1.0 / N).abs().sum(1)).mean()),
        "top_bin_share": float(occupancy.max(1).values.mean()),
    }
    if bins is not None:
        b = bins.detach().float()
        out["bins_range"] = float((b.max(1).values - b.min(1).values).mean())
    return out


@torch.no_grad()
def volume_sums(prob: Tensor) -> dict[str, Tensor]:
    """Per image of ``prob (B, N, H, W)``: Σₓ maxₙ P, Σₓ entropy, Σₓ Pₙ, and the pixels per image."""
    p = prob.detach().float()
    entropy = -(p * p.clamp_min(1e-30).log()).sum(1)
    return {"max_prob": p.amax(1).flatten(1).sum(1), "entropy": entropy.flatten(1).sum(1), "occupancy": p.flatten(2).sum(2),
            "pixels": torch.tensor(p.shape[-2] * p.shape[-1])}


def head_health(out) -> dict[str, float]:
    """All of the above for one :class:`~depthbins.discretization.base.HeadOutput`."""
    stats = disparity_health(out.disp)
    if out.prob is not None:
        stats.update(volume_health(out.prob, out.bins))
    return stats
