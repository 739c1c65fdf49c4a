"""Does ``loss.compile`` pay over the main job? Its model (``depthbins-train``'s defaults: ADDV-32,
64x192, B = 4), eager against compiled in one process: the compiled model's first steps (the compile),
then one step of each (and of the compiled objective with the heads' volume arithmetic eager) per round in a rotated order, the per-round ratio's median with a bootstrap 95 %
interval, and the break-even: how many steps the per-step saving needs to cover the compile, against
the main job's 516 training steps (3 epochs). Random frames; prints figures, asserts nothing.

    python bench/main_job_compile.py [--rounds 20]
"""

from __future__ import annotations

import argparse
import statistics
import time

import torch

from depthbins.app.perf import tune_allocator

tune_allocator()
from step_profile import build as profile_build  # noqa: E402  (bench/, beside this file)
from step_profile import training_step  # noqa: E402
from timing import interleaved_times, load_average, ratio_interval  # noqa: E402

H, W, BATCH, MAIN_JOB_STEPS = 64, 192, 4, 516


def build(compiled: bool, volume: bool = True):
    """The main job's training step (its head is ADDV-32, the config's default) at 64x192, B = 4."""
    built = profile_build("addv-32", BATCH, compiled, height=H, width=W)
    if not volume:  # loss.compile for the objective only: the heads' volume arithmetic eager
        from depthbins.discretization.base import ProbabilityEstimator

        for module in built[0].depth_net.modules():
            if isinstance(module, ProbabilityEstimator):
                module.compiled = False
    return training_step(built)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--rounds", type=int, default=20)
    args = ap.parse_args()
    steps = {"eager": build(False), "compiled": build(True), "compiled, volume eager": build(True, volume=False)}
    print(f"load before {load_average()}; torch threads {torch.get_num_threads()}; B={BATCH}, {W}x{H}", flush=True)
    steps["eager"]()
    t0 = time.perf_counter()
    steps["compiled"]()
    steps["compiled"]()
    first = time.perf_counter() - t0
    steps["compiled, volume eager"]()
    t = interleaved_times(steps, args.rounds)
    print(f"load after {load_average()}")
    eager, comp = statistics.median(t["eager"]), statistics.median(t["compiled"])
    m, lo, hi = ratio_interval([c / e for c, e in zip(t["compiled"], t["eager"])])
    compile_s = first - 2 * comp
    saving = eager - comp
    print(f"median step: eager {eager:.3f} s, compiled {comp:.3f} s; compiled / eager {m:.3f} [{lo:.3f}, {hi:.3f}] over {args.rounds} rounds")
    m2, lo2, hi2 = ratio_interval([c / e for c, e in zip(t["compiled, volume eager"], t["eager"])])
    print(f"  compiled objective with the volume eager: {statistics.median(t['compiled, volume eager']):.3f} s; / eager {m2:.3f} [{lo2:.3f}, {hi2:.3f}]")
    print(f"the compiled model's first two steps {first:.1f} s: about {compile_s:.1f} s of compiling")
    if saving > 0:
        print(f"break-even after {compile_s / saving:.0f} steps; over the main job's {MAIN_JOB_STEPS} steps compiling saves "
              f"{MAIN_JOB_STEPS * saving - compile_s:.0f} s of {MAIN_JOB_STEPS * eager:.0f} s ({(MAIN_JOB_STEPS * saving - compile_s) / (MAIN_JOB_STEPS * eager):.0%})")
    else:
        print("compiling does not pay at this scale")


if __name__ == "__main__":
    main()
