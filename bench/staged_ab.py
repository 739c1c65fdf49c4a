"""How the backward is staged, per head, in one process: full training steps (B = 8, 416x128, the
job's models from conf/, fused Adam, allocator tuned), every (head, staging) pair once per round in a
rotated order, and the per-round ratios' median with a bootstrap 95 % interval: each staging over the
first one per head, and each discrete head over the continuous one with every staging. The
stagings: ``one`` (one backward over the step, ``loss.staged_backward=false``), ``scales`` (a stage
per scale, ``loss.stage_images=0``), ``images`` (a stage per scale and image, ``loss.stage_images=1``,
the default). Prints figures; asserts nothing.

    python bench/staged_ab.py ROUNDS [eager|compile] [continuous,addv-128] [one,images] [BxHxW]

``BxHxW`` (default ``8x128x416``): the batch and image size, e.g. ``4x64x192`` for the main job's.
"""

from __future__ import annotations

import statistics
import sys
import time

from depthbins.app.perf import tune_allocator

tune_allocator()
from step_profile import build, training_step  # noqa: E402  (bench/, beside this file)
from timing import load_average, ratio_interval, rotated  # noqa: E402  (bench/, beside this file)

STAGINGS = {"one": ("loss.staged_backward=false",), "scales": ("loss.staged_backward=true", "loss.stage_images=0"),
            "images": ("loss.staged_backward=true", "loss.stage_images=1")}


def main() -> None:
    rounds = int(sys.argv[1])
    compiled = len(sys.argv) > 2 and sys.argv[2] == "compile"
    heads = (sys.argv[3] if len(sys.argv) > 3 else "continuous,addv-128").split(",")
    stagings = (sys.argv[4] if len(sys.argv) > 4 else "one,images").split(",")
    batch, height, width = (int(v) for v in (sys.argv[5] if len(sys.argv) > 5 else "8x128x416").split("x"))

    def make(head: str, staging: str):
        return training_step(build(head, batch, compiled, height=height, width=width, extra=STAGINGS[staging]))

    names = [(h, s) for h in heads for s in stagings]
    steps = {k: make(*k) for k in names}
    for k in names:  # warm-up (and, compiled, the compilation)
        steps[k]()
        steps[k]()
    t = {k: [] for k in names}
    print(f"{'compiled' if compiled else 'eager'}, B = {batch}, {width}x{height}; load before", load_average(), flush=True)
    for r in range(rounds):
        for k in rotated(names, r):
            t0 = time.perf_counter()
            steps[k]()
            t[k].append(time.perf_counter() - t0)
        print(f"  round {r + 1}", {f"{h}/{s}": round(t[h, s][-1], 3) for h, s in names}, flush=True)
    print("load after", load_average())
    for k in names:
        print(f"{k[0]} {k[1]}: median step {statistics.median(t[k]):.3f} s")
    for h in heads:
        for s in stagings[1:]:
            m, lo, hi = ratio_interval([a / b for a, b in zip(t[h, s], t[h, stagings[0]])])
            print(f"{h}: {s} / {stagings[0]} {m:.3f} [{lo:.3f}, {hi:.3f}]")
    if "continuous" in heads:
        for h in heads:
            if h == "continuous":
                continue
            for s in stagings:
                m, lo, hi = ratio_interval([a / b for a, b in zip(t[h, s], t["continuous", s])])
                print(f"{h} / continuous, {s}: {m:.3f} [{lo:.3f}, {hi:.3f}]")


if __name__ == "__main__":
    main()
