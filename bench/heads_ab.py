"""The discrete heads' step against the continuous head's, all three in one process: full training
steps (B = 8, 416x128, the job's models from conf/, fused Adam, allocator tuned), one step of each
per round in a rotated order, the per-round ratio's median with a bootstrap 95 % interval and the
issue-23 targets' verdicts (ADDV-32 <= 1.10x, ADDV-128 <= 1.25x). Beside bench/train_step.py (a
process per configuration, peak RSS, Monodepth2's real step): steps here are seconds apart, so a
ratio sees less of the machine's drift. Beside the wall-clock ratio, the ratio of the process's CPU
time (both threads; time the hypervisor steals from this VM is not in it, so it moves less on a
shared host). Prints figures; asserts nothing.

    python bench/heads_ab.py ROUNDS eager|compile
"""

from __future__ import annotations

import statistics
import sys
import time

from depthbins.app.perf import tune_allocator

tune_allocator()
from step_profile import build, training_step  # noqa: E402  (bench/, beside this file)
from timing import load_average, ratio_interval, rotated, verdict  # noqa: E402  (bench/, beside this file)


def main() -> None:
    rounds, compiled = int(sys.argv[1]), sys.argv[2] == "compile"
    names = ["continuous", "addv-32", "addv-128"]
    steps = {n: training_step(build(n, 8, compiled)) for n in names}

    def step(n):
        steps[n]()

    for n in names:  # warm-up (and, compiled, the compilation)
        step(n)
        step(n)
    t = {n: [] for n in names}
    cpu = {n: [] for n in names}
    print(f"{'compiled' if compiled else 'eager'}; load before", load_average(), flush=True)
    for r in range(rounds):
        for n in rotated(names, r):
            t0, c0 = time.perf_counter(), time.process_time()
            step(n)
            t[n].append(time.perf_counter() - t0)
            cpu[n].append(time.process_time() - c0)
        print(f"  round {r + 1}", {n: round(t[n][-1], 3) for n in names}, "cpu", {n: round(cpu[n][-1], 3) for n in names}, flush=True)
    print("load after", load_average())
    for n, target_ in (("addv-32", 1.10), ("addv-128", 1.25)):
        m, lo, hi = ratio_interval([a / b for a, b in zip(t[n], t["continuous"])])
        cm, clo, chi = ratio_interval([a / b for a, b in zip(cpu[n], cpu["continuous"])])
        print(f"{n} / continuous: {m:.3f} [{lo:.3f}, {hi:.3f}]  target <= {target_}: {verdict(lo, hi, target_)}  (median step {statistics.median(t[n]):.3f} s);"
              f"  process CPU time {cm:.3f} [{clo:.3f}, {chi:.3f}]: {verdict(clo, chi, target_)}")
    print(f"continuous median step {statistics.median(t['continuous']):.3f} s (CPU {statistics.median(cpu['continuous']):.3f} s)")


if __name__ == "__main__":
    main()
