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

All are plain floats, computed without gradients; for the fused training volume chunk by chunk.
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
def volume_health(prob: Tensor | None = None, bins: Tensor | None = None, volume=None, chunks=None) -> dict[str, float]:
    """Volume statistics of a ``(B, N, H, W)`` probability volume, of a fused training
    :class:`~depthbins.discretization.volume.Volume` (computed chunk by chunk), or of ``chunks``,
    an iterable of ``(b, N, H, W)`` volumes of consecutive images."""
    if volume is not None:
        chunks = (volume.chunk_prob(sl) for sl in volume.chunks())
    if chunks is not None:
        parts, shape = [], None
        for p in chunks:
            parts.append(_volume_sums(p))
            shape = tuple(p.shape)
        sums = {k: torch.cat([p[k] for p in parts]) for k in parts[0]}
        B, N, H, W = len(sums["occupancy"]), *shape[1:]
    else:
        B, N, H, W = prob.shape
        sums = _volume_sums(prob.detach().float())
    pixels = H * W
    occupancy = sums["occupancy"] / pixels  # (B, N)
    out = {
        "max_prob": float(sums["max_prob"].sum() / (B * pixels)),
        "entropy": float(sums["entropy"].sum() / (B * pixels) / math.log(N)),
        "occupancy_dev": float((0.5 * (occupancy - 1.0 / N).abs().sum(1)).mean()),
        "top_bin_share": float(occupancy.max(1).values.mean()),
    }
    if bins is not None:
        b = bins.detach().float()
        out["bins_range"] = float((b.max(1).values - b.min(1).values).mean())
    return out


def _volume_sums(prob: Tensor) -> dict[str, Tensor]:
    """Per image: Σₓ maxₙ P, Σₓ entropy, Σₓ Pₙ."""
    p = prob.float()
    entropy = -(p * p.clamp_min(1e-30).log()).sum(1)
    return {"max_prob": p.amax(1).flatten(1).sum(1), "entropy": entropy.flatten(1).sum(1), "occupancy": p.flatten(2).sum(2)}


def head_health(out) -> dict[str, float]:
    """All of the above for one :class:`~depthbins.discretization.base.HeadOutput`."""
    stats = disparity_health(out.disp)
    if out.volume is not None or out.prob is not None:
        stats.update(volume_health(out.prob, out.bins, out.volume))
    elif out.deferred and getattr(out.head, "num_bins", None):  # run by the objective's per-image stages: once more, image by image
        x = out.cut[0].detach()
        with torch.no_grad():
            stats.update(volume_health(bins=out.bins, chunks=(out.head(x[i:i + 1]).prob for i in range(x.shape[0]))))
    return stats
