"""The logits convolution's weight-gradient route measured where it runs: inside the fused head.

``bench/conv_backward.py`` times the routes on their own, on random tensors; there the NCHW copies
looked faster than the im2col product below N = 64. In the head the gradient it reads has just been
written by the backward's bracket and the product's im2col rows come from features the forward read,
and the order came out differently. This bench runs one discrete head's forward and backward with the
uniformizing loss (the head's whole training work, B = 8, 416x128, channels-last decoder features) at
every scale, per round once with each ``PRODUCT_MIN_BINS`` setting in a rotated order, and prints the
medians: ``product`` (every bin count by the product), ``nchw`` (every bin count by aten on NCHW
copies) and the default. Prints figures; asserts nothing.

    python bench/weight_grad_in_head.py [--bins 16 32 64 128] [--rounds 9]
"""

from __future__ import annotations

import argparse
import statistics
import time

import torch

from depthbins.app.perf import tune_allocator

tune_allocator()
from step_profile import CHANNELS, H, W, build  # noqa: E402  (bench/, beside this file)
from timing import load_average, ratio_interval, rotated  # noqa: E402

from depthbins.discretization import volume as V  # noqa: E402
from depthbins.losses.uniformizing import uniformizing_loss  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--bins", type=int, nargs="+", default=[16, 32, 64, 128])
    ap.add_argument("--rounds", type=int, default=9)
    args = ap.parse_args()
    default = V.PRODUCT_MIN_BINS
    settings = {"product": 2, "nchw": 10**9, f"default ({default})": default}
    print(f"load before {load_average()}; torch threads {torch.get_num_threads()}; B=8, {W}x{H}", flush=True)
    for n in args.bins:
        model = build(f"addv-{n}", 8)[0]
        total = {k: [0.0] * args.rounds for k in settings}
        for s, ch in CHANNELS.items():
            head = model.depth_net.decoder.head(s)
            feats = torch.randn(8, ch, H >> s, W >> s).contiguous(memory_format=torch.channels_last).requires_grad_(True)

            def run():
                out = head(feats)
                (out.disp.mean() + uniformizing_loss(None, None, volume=out.volume)).backward()

            t = {k: [] for k in settings}
            for k in settings:  # warm-up
                V.PRODUCT_MIN_BINS = settings[k]
                run()
            for r in range(args.rounds):
                for k in rotated(list(settings), r):
                    V.PRODUCT_MIN_BINS = settings[k]
                    t0 = time.perf_counter()
                    run()
                    t[k].append(time.perf_counter() - t0)
                    total[k][r] += t[k][-1]
            print(f"N={n} s{s}: " + ", ".join(f"{k} {statistics.median(v) * 1e3:.1f} ms" for k, v in t.items()), flush=True)
        m, lo, hi = ratio_interval([a / b for a, b in zip(total["product"], total["nchw"])])
        print(f"N={n} all scales: product / nchw {m:.3f} [{lo:.3f}, {hi:.3f}]", flush=True)
    V.PRODUCT_MIN_BINS = default
    print(f"load after {load_average()}")


if __name__ == "__main__":
    main()
