"""Benchmark: Eigen evaluation of 697 frames at 416x128 (the Eigen test split's size) on this
machine — depth net forward at B=12 plus the per-image protocol against 375x1242 sparse maps —
for the eager network (all four heads, as training runs it), the inference copy that
``depthbins-eval`` runs (scale 0, BatchNorm folded, channels-last; ``fast_inference=true``), and
the inference copy under bf16 autocast (``precision=bf16-mixed``), with the largest disparity
difference to eager. ``bench/eval_e2e.py`` times the whole ``depthbins-eval`` command.

Uses random weights and random inputs (the time does not depend on the values). Prints figures.
Usage: python bench/evaluation.py [--frames 697]
"""

from __future__ import annotations

import argparse
import contextlib
import time

import numpy as np
import torch



def main() -> None:
    from depthbins.geometry import disp_to_depth
    from depthbins.metrics import EigenDepthMetric
    from depthbins.networks.inference import inference_copy
    from depthbins.stack import build_model

    ap = argparse.ArgumentParser()
    ap.add_argument("--frames", type=int, default=697)
    ap.add_argument("--batch", type=int, default=12)
    args = ap.parse_args()
    rng = np.random.default_rng(0)
    gt = rng.uniform(1, 80, (375, 1242)).astype(np.float32)
    gt[rng.random(gt.shape) < 0.95] = 0  # Velodyne-like sparsity
    gt = torch.from_numpy(gt)
    print(f"Eigen evaluation, {args.frames} frames at 416x128, B={args.batch}, torch threads {torch.get_num_threads()}")
    for name, strategy in (("continuous", "continuous"), ("ADDV-32", "addv")):
        net = build_model([f"discretization={strategy}", "bins=32"]).depth_net.eval()  # the job's net, from conf/
        fast = inference_copy(net)
        probe = torch.rand(2, 3, 128, 416)
        variants = {
            "eager, 4 heads": (lambda x: net(x)[0].disp, contextlib.nullcontext),
            "inference copy": (lambda x: fast(x, scales=(0,))[0].disp, contextlib.nullcontext),
            "copy + bf16": (lambda x: fast(x, scales=(0,))[0].disp, lambda: torch.autocast("cpu", dtype=torch.bfloat16)),
        }
        with torch.inference_mode():
            reference = net(probe)[0].disp
        for variant, (forward_fn, autocast) in variants.items():
            metric = EigenDepthMetric()
            forward = 0.0
            with torch.inference_mode(), autocast():
                diff = (forward_fn(probe).float() - reference).abs().max().item()
                t0 = time.perf_counter()
                for start in range(0, args.frames, args.batch):
                    n = min(args.batch, args.frames - start)
                    x = torch.rand(n, 3, 128, 416)
                    t1 = time.perf_counter()
                    disp = forward_fn(x).float()
                    forward += time.perf_counter() - t1
                    scaled, _ = disp_to_depth(disp, 0.1, 100.0)
                    metric.update(scaled, [gt] * n)
            total = time.perf_counter() - t0
            metric.compute()
            print(f"  {name:<10} {variant:<15} total {total:6.1f} s  (network {forward:5.1f} s = {forward / args.frames * 1e3:5.1f} ms/frame, "
                  f"protocol {total - forward:5.1f} s)  max |disp - eager| {diff:.1e}")


if __name__ == "__main__":
    main()
