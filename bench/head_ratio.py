"""Benchmark: each discrete head's training step over the continuous head's, the heads alternated in
one process, so that the ratio is not buried under the spread between processes.

    python bench/head_ratio.py [--shapes 64x192x4,96x320x8] [--heads continuous,addv-32,addv-128] [--rounds 12] [--override accel.compile=true]
    python bench/head_ratio.py --heads continuous,addv-128,addv-128+discretization.logits_kernel=1   # a head with overrides of its own

Issue 36's targets: ADDV-32 within 1.10× and ADDV-128 within 1.25× of the continuous step.
``bench/train_step.py`` runs every row in a process of its own (it must: a row of an earlier commit
imports other code), and there the same configuration's step moves by up to 2× between processes at
64×192 B 4, which leaves its head ratios unresolved. Here one process builds the job's training step
(:func:`peak_memory.training_step`: this checkout's ``conf/``, its execution defaults, random
frames) for every head, warms each up, and times one step of each per round in a rotated order;
a figure is the median of the per-round ratios with its bootstrap 95 % interval (``timing.py``).
Prints figures; asserts nothing. Peak RSS is not reported: one process cannot tell it apart per head.
"""

from __future__ import annotations

import argparse
import statistics

from peak_memory import training_step  # noqa: E402  (bench/, beside this file; it tunes the allocator first)
from timing import cpu_name, interleaved_times, ratio_interval, verdict  # noqa: E402

#: Issue 36's ratio to the continuous step, per bin count.
TARGETS = {32: 1.10, 128: 1.25}
SHAPES = "64x192x4,96x320x8,128x416x8,192x640x12"


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--shapes", default=SHAPES, help="height x width x batch, comma-separated")
    ap.add_argument("--heads", default="continuous,addv-32,addv-128", help="the first is the yardstick")
    ap.add_argument("--rounds", type=int, default=12)
    ap.add_argument("--warmup", type=int, default=2, help="untimed steps of each head first")
    ap.add_argument("--override", action="append", default=[], help="a config override for every head (e.g. accel.compile=true)")
    args = ap.parse_args()
    heads = args.heads.split(",")
    extra = f", {' '.join(args.override)}" if args.override else ""
    print(f"Training step, heads alternated in one process, {args.rounds} rounds{extra}; {cpu_name()}", flush=True)
    for shape in args.shapes.split(","):
        height, width, batch = (int(v) for v in shape.split("x"))
        steps = {head: training_step(head, "auto", height, width, batch, tuple(args.override))[1] for head in heads}
        for step in steps.values():
            for _ in range(args.warmup):
                step()
        times = interleaved_times(steps, args.rounds)
        print(f"{width}x{height} B {batch}", flush=True)
        for head in heads:
            ratios = [t / b for t, b in zip(times[head], times[heads[0]])]
            median, low, high = ratio_interval(ratios)
            step_s = statistics.median(times[head])
            line = f"  {head:12s} step {step_s:.3f} s"
            if head != heads[0]:
                bins = int(head.split("+")[0].split("-")[1]) if head.startswith("addv-") else None
                target = TARGETS.get(bins)
                line += f"  / {heads[0]} {median:.3f} [{low:.3f}, {high:.3f}]"
                if target:
                    line += f"  ≤ {target:.2f}: {verdict(low, high, target)}"
            print(line, flush=True)
        del steps


if __name__ == "__main__":
    main()
