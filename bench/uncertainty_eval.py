"""Benchmark: what scoring the uncertainty costs an Eigen evaluation of 697 frames at 416x128.

The target (issue 19): with the volume's sources (entropy, std, depth_std) the evaluation takes at
most 1.3x the time without uncertainty. Each round walks the frames once and runs every configuration
on each batch, in an order rotated per batch (the machine's load drifts over minutes: interleaving
batch by batch puts the drift on all configurations alike); the figure per configuration is the
median over rounds of its time divided by its baseline's in the same round, with a bootstrap 95 % interval, and "not resolved"
where the interval straddles the target. What each configuration times is what ``test_step`` does:
the inference copy's forward (scale 0), the sources, the per-image protocol against 375x1242 sparse
maps (the depth errors and the sparsification of every source). ``post`` (the continuous head's
source) needs a second forward pass and is reported against its own baseline, not the target.

Random weights and inputs (the time does not depend on the values). Prints figures.
Usage: python bench/uncertainty_eval.py [--frames 697] [--rounds 5] [--heads ADDV-32,continuous]
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch


from timing import load_average, ratio_interval, rotated, verdict  # noqa: E402  (bench/, beside this file)

TARGET = 1.3


def main() -> None:
    from depthbins.uncertainty.sources import VOLUME_SOURCES, UncertaintyInputs, compute_sources, needs_flip
    from depthbins.metrics import EigenDepthMetric
    from depthbins.networks.inference import inference_copy
    from depthbins.stack import build_model

    ap = argparse.ArgumentParser()
    ap.add_argument("--frames", type=int, default=697)
    ap.add_argument("--batch", type=int, default=12)
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--heads", default="ADDV-32,continuous", help="which heads' pairs to time (ADDV-32: the target; continuous: post)")
    args = ap.parse_args()
    rng = np.random.default_rng(0)
    gts = []
    for _ in range(4):  # a few distinct sparse maps, cycled
        gt = rng.uniform(1, 80, (375, 1242)).astype(np.float32)
        gt[rng.random(gt.shape) < 0.95] = 0  # Velodyne-like sparsity
        gts.append(torch.from_numpy(gt))
    nets = {"ADDV-32": inference_copy(build_model(["discretization=addv", "bins=32"]).depth_net.eval()),  # the job's nets, from conf/
            "continuous": inference_copy(build_model(["discretization=continuous"]).depth_net.eval())}
    configs = {  # name: (net, sources, baseline name)
        "ADDV-32, no uncertainty": ("ADDV-32", (), None),
        "ADDV-32, " + "+".join(VOLUME_SOURCES): ("ADDV-32", VOLUME_SOURCES, "ADDV-32, no uncertainty"),
        "continuous, no uncertainty": ("continuous", (), None),
        "continuous, post": ("continuous", ("post",), "continuous, no uncertainty"),
    }
    heads = {h.strip() for h in args.heads.split(",")}
    configs = {name: c for name, c in configs.items() if c[0] in heads}

    def one_batch(name: str, x: torch.Tensor, start: int, metric) -> float:
        """``test_step``'s work for one batch under one configuration; returns its seconds."""
        net_name, sources, _ = configs[name]
        net = nets[net_name]
        t0 = time.perf_counter()
        out = net(x, scales=(0,))[0]
        scaled, _ = net.to_depth(out.disp)
        flipped = net.to_depth(net(x.flip(-1), scales=(0,))[0].disp)[0].flip(-1) if needs_flip(sources) else None
        maps = compute_sources(sources, UncertaintyInputs(scaled, out.prob, out.bins, net.to_depth, flipped)) if sources else None
        metric.update(scaled, [gts[(start + i) % len(gts)] for i in range(len(x))], list(range(start, start + len(x))), maps)
        return time.perf_counter() - t0

    print(f"Uncertainty in the Eigen evaluation: {args.frames} frames at 416x128, B={args.batch}, {args.rounds} rounds, "
          f"torch threads {torch.get_num_threads()}; load before: {load_average()}")
    print("  (each round walks the frames once and runs every configuration on each batch, the order rotated per batch:"
          " the machine's drift over minutes falls on all of them alike)")
    names = list(configs)
    times: dict[str, list[float]] = {n: [] for n in names}
    for r in range(args.rounds):
        metrics = {n: EigenDepthMetric(uncertainty_sources=configs[n][1]) for n in names}
        spent = dict.fromkeys(names, 0.0)
        gen = torch.Generator().manual_seed(r)
        with torch.inference_mode():
            for k, start in enumerate(range(0, args.frames, args.batch)):
                x = torch.rand(min(args.batch, args.frames - start), 3, 128, 416, generator=gen)
                for name in rotated(names, k + r):
                    spent[name] += one_batch(name, x, start, metrics[name])
            for name in names:
                t0 = time.perf_counter()
                metrics[name].compute()
                spent[name] += time.perf_counter() - t0
        for name in names:
            times[name].append(spent[name])
        print(f"  round {r + 1}: " + ", ".join(f"{n} {times[n][-1]:.1f} s" for n in names), flush=True)
    print(f"load after: {load_average()}")
    for name, (_, sources, base) in configs.items():
        if base is None:
            print(f"  {name:<40} median {np.median(times[name]):6.1f} s")
            continue
        med, lo, hi = ratio_interval(np.array(times[name]) / np.array(times[base]))
        target = "" if "post" in sources else f"  target <= {TARGET}x: {verdict(lo, hi, TARGET)}"
        print(f"  {name:<40} median {np.median(times[name]):6.1f} s  = {med:.3f}x its baseline [{lo:.3f}, {hi:.3f}]{target}")


if __name__ == "__main__":
    main()
