"""The occupancy of a volume that is not kept (ADDV-128's scale 0 at 416x128, B = 8, channels-last):
recomputed at every pixel (the route before) against :meth:`Volume.sparse_weighted_sum` (the fewer
of the kept or the dropped pixels), for auto-masks keeping 50, 85 and 95 % of the pixels at random;
rounds rotated, the per-round ratio's median with a bootstrap 95 % interval, and the largest
difference of the totals (float32 round-off of sums over 53 248 pixels). Prints figures; asserts
nothing (record: bench/records/sparse_occupancy.log).

    python bench/occupancy.py [--rounds 5] [--batch 8]
"""

from __future__ import annotations

import argparse
import statistics

import torch

from depthbins.app.perf import tune_allocator

tune_allocator()
from depthbins.discretization import volume as V  # noqa: E402
from timing import median_call_time, ratio_interval, rotated  # noqa: E402  (bench/, beside this file)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--batch", type=int, default=8)
    ap.add_argument("--size", type=int, nargs=2, default=[128, 416], metavar=("H", "W"))
    args = ap.parse_args()
    torch.manual_seed(0)
    B, C, N, (H, W) = args.batch, 16, 128, args.size
    x = torch.randn(B, C, H + 2, W + 2).contiguous(memory_format=torch.channels_last).requires_grad_(True)
    weight, bias = torch.randn(N, C, 3, 3) * 0.1, torch.zeros(N)
    V.CACHE_BYTES = 0  # not kept, whatever the size
    V.HOLD_FOR_OCCUPANCY = False  # nor held for the occupancy (the default route since; this bench times the one before)
    _, volume = V.volume_head(x, weight, bias, torch.rand(B, N).sort(1).values)

    def everywhere(weights):
        return torch.cat([V.contract_pixels(prob, weights[sl]) for sl, prob in volume.cached_probs()])

    for kept in (0.5, 0.85, 0.95):
        weights = (torch.rand(B, 1, H, W) < kept).float()
        diff = (volume.sparse_weighted_sum(weights) - everywhere(weights)).abs().max().item()
        fns = {"every pixel": lambda: everywhere(weights), "fewer pixels": lambda: volume.sparse_weighted_sum(weights)}
        t: dict[str, list[float]] = {k: [] for k in fns}
        for r in range(args.rounds):
            for k in rotated(list(fns), r):
                t[k].append(median_call_time(fns[k], 1))
        m, lo, hi = ratio_interval([a / b for a, b in zip(t["fewer pixels"], t["every pixel"])])
        print(f"kept {kept:.2f}: every pixel {1e3 * statistics.median(t['every pixel']):.0f} ms, fewer pixels "
              f"{1e3 * statistics.median(t['fewer pixels']):.0f} ms, ratio {m:.2f} [{lo:.2f}, {hi:.2f}], largest difference {diff:.1e}", flush=True)


if __name__ == "__main__":
    main()
