"""The networks' stride-1 3x3 convolutions: oneDNN's channels-last weight gradient against one im2col
product (``depthbins.networks.cpu_conv``), per convolution shape of the job's depth and pose nets
(B = 8, 416x128, continuous head), and the full training step with the route off and on.

Part 1 records every eligible convolution's input in one forward pass, then times, per shape and
round (the two routes in a rotated order), the weight (and bias) gradient alone on random tensors of
that shape, and sums them over the step. Part 2 builds the continuous model twice (the product route
on and off, ``model.product_weight_grad``) and times their full training steps interleaved, one step
of each per round: the median per-round ratio with its bootstrap 95 % interval. Prints figures;
asserts nothing.

    python bench/net_weight_grad.py [--rounds 5] [--step-rounds 12]
"""

from __future__ import annotations

import argparse
import statistics
from collections import Counter

import torch
import torch.nn.functional as F

from depthbins.app.perf import tune_allocator

tune_allocator()
from step_profile import build, training_step  # noqa: E402  (bench/, beside this file)
from timing import interleaved_times, load_average, median_call_time, ratio_interval, rotated  # noqa: E402

from depthbins.discretization.volume import conv3x3_weight_grad  # noqa: E402
from depthbins.networks import cpu_conv  # noqa: E402


def conv_shapes(built) -> Counter:
    """``{(input shape, padding, has bias, weight shape): count}`` of the stride-1 3x3 convolutions
    to 16 channels or more (the candidates, whatever ``cpu_conv.MIN_OUT_CHANNELS``) that one forward
    pass of :func:`build`'s model runs."""
    model, _, K, frames, target = built
    seen: Counter = Counter()

    def hook(m, inp, _out):
        seen[(tuple(inp[0].shape), tuple(m.padding), m.bias is not None, tuple(m.weight.shape))] += 1

    convs = [m for m in model.modules() if cpu_conv.eligible(m, min_out_channels=16)]
    handles = [m.register_forward_hook(hook) for m in convs]
    with torch.no_grad():
        model(target, [frames[:, 1:]], K, frames[:, 0], frames[:, 1:])
    for h in handles:
        h.remove()
    return seen


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--rounds", type=int, default=5, help="rounds per convolution shape (0: only the step)")
    ap.add_argument("--step-rounds", type=int, default=12, help="rounds of the full step, route off and on (0: only the shapes)")
    args = ap.parse_args()
    print(f"load before {load_average()}; torch threads {torch.get_num_threads()}; B=8, 416x128", flush=True)
    built = build("continuous", 8, product_weight_grad=False)
    shapes = conv_shapes(built)
    cl = torch.channels_last
    totals = {"oneDNN": 0.0, "product": 0.0, "route": 0.0}
    for (xs, pad, has_b, ws), count in [] if args.rounds == 0 else sorted(shapes.items(), key=lambda kv: -kv[0][0][2]):
        x = torch.randn(xs).contiguous(memory_format=cl)
        w = torch.randn(ws) * 0.05
        g = torch.randn_like(F.conv2d(x, w, None, padding=pad)).contiguous(memory_format=cl)
        n = ws[0]
        routes = {
            "oneDNN": lambda: torch.ops.aten.convolution_backward(g, x, w, [n] if has_b else None, [1, 1], list(pad), [1, 1], False, [0, 0], 1,
                                                                   [False, True, has_b]),
            "product": lambda: conv3x3_weight_grad(g, F.pad(x, (pad[1], pad[1], pad[0], pad[0])).contiguous(memory_format=cl) if any(pad) else x),
        }
        t = {k: [] for k in routes}
        for r in range(args.rounds):
            for k in rotated(list(routes), r):
                t[k].append(median_call_time(routes[k], 3))
        med = {k: statistics.median(v) * 1e3 for k, v in t.items()}
        totals["oneDNN"] += med["oneDNN"] * count
        totals["product"] += med["product"] * count
        totals["route"] += med["product" if ws[0] >= cpu_conv.MIN_OUT_CHANNELS else "oneDNN"] * count
        print(f"x {xs} w {ws} padding {pad} bias {has_b} x{count}: oneDNN {med['oneDNN']:.1f} ms, product {med['product']:.1f} ms", flush=True)
    if args.rounds:
        print(f"weight gradients of these convolutions per step: all by oneDNN {totals['oneDNN']:.0f} ms, all by the product "
              f"{totals['product']:.0f} ms, the product from {cpu_conv.MIN_OUT_CHANNELS} output channels (the default) {totals['route']:.0f} ms",
              flush=True)

    if not args.step_rounds:
        return
    steps = {"route off": training_step(built), "route on": training_step(build("continuous", 8, product_weight_grad=True))}
    for s in steps.values():
        s()
        s()
    times = interleaved_times(steps, args.step_rounds, report=True)
    m, lo, hi = ratio_interval([a / b for a, b in zip(times["route on"], times["route off"])])
    print(f"continuous step, route on / off: {m:.3f} [{lo:.3f}, {hi:.3f}]  (median steps {statistics.median(times['route off']):.3f} s off, "
          f"{statistics.median(times['route on']):.3f} s on)")
    print(f"load after {load_average()}")


if __name__ == "__main__":
    main()
