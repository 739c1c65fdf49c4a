"""The logits convolution's weight gradient, three routes, at every decoder scale of a 416x128 step.

For each bin count N and scale s (C = 16·2^s decoder channels, a chunk of the fused volume's images,
channels-last as in training), per round and in a rotated order: aten's ``convolution_backward`` on
the channels-last tensors (oneDNN), the same on NCHW copies, and
:func:`depthbins.discretization.volume.conv3x3_weight_grad` (im2col view + one product). Prints the
median time per 8 images and each route's per-round ratio to oneDNN's with a bootstrap 95 % interval;
the ``route`` column is what :func:`~depthbins.discretization.volume.conv3x3_backward` picks. Asserts
nothing (a record: bench/records/conv_backward.log).

    python bench/conv_backward.py [--rounds 5] [--bins 32 64 128]
"""

from __future__ import annotations

import argparse
import statistics

import torch

from depthbins.app.perf import tune_allocator

tune_allocator()
from depthbins.discretization import volume as V  # noqa: E402
from timing import load_average, median_call_time, ratio_interval, rotated  # noqa: E402  (bench/, beside this file)

H, W = 128, 416
CHANNELS = {0: 16, 1: 32, 2: 64, 3: 128}


def routes(N: int, s: int):
    """``(images per chunk, {route: fn})`` for N bins at scale s."""
    C, h, w = CHANNELS[s], H >> s, W >> s
    b = min(8, max(1, V.CHUNK_BYTES // (N * h * w * 4)))
    torch.manual_seed(0)
    x = torch.randn(b, C, h + 2, w + 2).contiguous(memory_format=torch.channels_last)
    g = torch.randn(b, N, h, w).contiguous(memory_format=torch.channels_last)
    weight = torch.randn(N, C, 3, 3)

    def aten(grad, inp):
        return torch.ops.aten.convolution_backward(grad, inp, weight, [N], [1, 1], [0, 0], [1, 1], False, [0, 0], 1, [False, True, True])

    return b, {"onednn_cl": lambda: aten(g, x), "onednn_nchw_copies": lambda: aten(g.contiguous(), x.contiguous()),
               "product": lambda: V.conv3x3_weight_grad(g, x)}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--bins", type=int, nargs="+", default=[32, 64, 128])
    args = ap.parse_args()
    print(f"load average before: {load_average()}; torch threads {torch.get_num_threads()}", flush=True)
    cases = [(N, s) for N in args.bins for s in CHANNELS]
    built = {case: routes(*case) for case in cases}
    times: dict[tuple, dict[str, list[float]]] = {case: {name: [] for name in built[case][1]} for case in cases}
    for r in range(args.rounds):
        for case in cases:
            b, fns = built[case]
            for name in rotated(list(fns), r):
                times[case][name].append(median_call_time(fns[name]) * 8 / b)
        print(f"  round {r + 1} done", flush=True)
    print(f"load average after: {load_average()}\n")
    print(f"{'N':>4} {'s':>2} {'C':>4}  {'onednn_cl ms':>12} {'nchw_copies ms':>15} {'product ms':>11}   {'nchw/cl':>20} {'product/cl':>20}  route")
    for N, s in cases:
        t = times[(N, s)]
        med = {k: 1e3 * statistics.median(v) for k, v in t.items()}
        cells = []
        for k in ("onednn_nchw_copies", "product"):
            m, lo, hi = ratio_interval([a / c for a, c in zip(t[k], t["onednn_cl"])])
            cells.append(f"{m:.2f} [{lo:.2f}, {hi:.2f}]")
        route = "product" if N >= V.PRODUCT_MIN_BINS else "nchw_copies"
        print(f"{N:>4} {s:>2} {CHANNELS[s]:>4}  {med['onednn_cl']:>12.1f} {med['onednn_nchw_copies']:>15.1f} {med['product']:>11.1f}   {cells[0]:>20} {cells[1]:>20}  {route}")


if __name__ == "__main__":
    main()
