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
from timing import load_average, ratio_interval, rotated  # noqa: E402  (bench/, beside this file)

H, W, BATCH, MAIN_JOB_STEPS = 64, 192, 4, 516


def build(compiled: bool, volume: bool = True):
    from depthbins.geometry import DEFAULT_NORMALISED_K, scale_intrinsics
    from depthbins.stack import build_model

    torch.manual_seed(0)
    model = build_model([f"loss.compile={str(compiled).lower()}"])
    if not volume:  # loss.compile for the objective only: the heads' volume arithmetic eager
        from depthbins.discretization.base import ProbabilityEstimator

        for module in model.depth_net.modules():
            if isinstance(module, ProbabilityEstimator):
                module.compiled = False
    opt = torch.optim.Adam(model.parameters(), 1e-4, fused=True)
    Ks, _ = scale_intrinsics(DEFAULT_NORMALISED_K, W, H, 4)
    K = [torch.from_numpy(k)[None].repeat(BATCH, 1, 1) for k in Ks]
    frames = torch.rand(BATCH, 3, 3, H, W)
    target = [torch.nn.functional.interpolate(frames[:, 0], scale_factor=1 / 2**s, mode="area") if s else frames[:, 0] for s in range(4)]

    def step():
        opt.zero_grad(set_to_none=True)
        model(target, [frames[:, 1:]], K, frames[:, 0], frames[:, 1:]).losses.loss.backward()
        opt.step()

    return step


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
    t = {n: [] for n in steps}
    for r in range(args.rounds):
        for n in rotated(list(steps), r):
            t0 = time.perf_counter()
            steps[n]()
            t[n].append(time.perf_counter() - t0)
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
