"""Benchmark: how many images a stage of the staged step (``accel.staging``) should hold, timed in
one process so that the sizes compare on the same model, batch and allocator.

    python bench/stage_size.py --head addv-32 --shape 96x320x8 --sizes 1,2,4,8,0

The job's training step of this checkout (:func:`peak_memory.training_step`, random frames); each
repetition times one step per stage size (0 = ``accel.staging=off``), the sizes' order rotated
from repetition to repetition. Prints, per size, the median step and the median of its
per-repetition ratios to the first size with their 20–80 % range. It times the stage size alone:
``bench/train_step.py`` times the defaults against earlier commits and reports the peak RSS, which
one process cannot tell apart per size. Prints figures; asserts nothing.
"""

from __future__ import annotations

import argparse
import statistics
import time

from peak_memory import training_step  # noqa: E402  (bench/, beside this file; it tunes the allocator first)

import depthbins.staging as staging  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--head", default="addv-32", help="continuous, addv-32, addv-128, …")
    ap.add_argument("--shape", default="96x320x8", help="height x width x batch")
    ap.add_argument("--sizes", default="1,4,0", help="images a stage, comma-separated; 0 = one backward over the step")
    ap.add_argument("--reps", type=int, default=12)
    args = ap.parse_args()
    height, width, batch = (int(v) for v in args.shape.split("x"))
    model, step = training_step(args.head, "auto", height, width, batch)
    sizes = [int(v) for v in args.sizes.split(",")]
    chosen = [sizes[0]]
    staging.images_per_stage = lambda *_: chosen[0]  # the size under test, whatever auto would choose

    def timed(size: int) -> float:
        chosen[0], model.staging = size, ("auto" if size else "off")
        t0 = time.perf_counter()
        step()
        return time.perf_counter() - t0

    for size in sizes:  # warm-up
        timed(size)
    times: dict[int, list[float]] = {size: [] for size in sizes}
    for r in range(args.reps):
        for size in sizes[r % len(sizes):] + sizes[: r % len(sizes)]:
            times[size].append(timed(size))
    for size in sizes:
        ratios = sorted(a / b for a, b in zip(times[size], times[sizes[0]]))
        low, high = ratios[len(ratios) // 5], ratios[-1 - len(ratios) // 5]
        print(f"{args.head} {args.shape} images a stage {size or 'off'}: step {statistics.median(times[size]):.3f} s, "
              f"/ {sizes[0] or 'off'}: {statistics.median(ratios):.3f} [{low:.3f}, {high:.3f}]", flush=True)


if __name__ == "__main__":
    main()
