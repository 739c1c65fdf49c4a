"""The staged backward against one backward over the step (``loss.staged_backward`` true / false), per
head, in one process: full training steps (B = 8, 416x128, the job's models from conf/, fused Adam,
allocator tuned), every (head, staging) pair once per round in a rotated order, and the per-round
ratios' median with a bootstrap 95 % interval: staged / not per head, and each discrete head over the
continuous one with either setting. Prints figures; asserts nothing.

    python bench/staged_ab.py ROUNDS [eager|compile] [continuous,addv-128]
"""

from __future__ import annotations

import statistics
import sys
import time

from depthbins.app.perf import tune_allocator

tune_allocator()
from step_profile import build, training_step  # noqa: E402  (bench/, beside this file)
from timing import load_average, ratio_interval, rotated  # noqa: E402  (bench/, beside this file)


def main() -> None:
    rounds = int(sys.argv[1])
    compiled = len(sys.argv) > 2 and sys.argv[2] == "compile"
    heads = (sys.argv[3] if len(sys.argv) > 3 else "continuous,addv-128").split(",")

    def make(head: str, staged: str):
        return training_step(build(head, 8, compiled, extra=(f"loss.staged_backward={staged}",)))

    names = [(h, s) for h in heads for s in ("false", "true")]
    steps = {k: make(*k) for k in names}
    for k in names:  # warm-up (and, compiled, the compilation)
        steps[k]()
        steps[k]()
    t = {k: [] for k in names}
    print(f"{'compiled' if compiled else 'eager'}; load before", load_average(), flush=True)
    for r in range(rounds):
        for k in rotated(names, r):
            t0 = time.perf_counter()
            steps[k]()
            t[k].append(time.perf_counter() - t0)
        print(f"  round {r + 1}", {f"{h}/staged={s}": round(t[h, s][-1], 3) for h, s in names}, flush=True)
    print("load after", load_average())
    for k in names:
        print(f"{k[0]} staged={k[1]}: median step {statistics.median(t[k]):.3f} s")
    for h in heads:
        m, lo, hi = ratio_interval([a / b for a, b in zip(t[h, "true"], t[h, "false"])])
        print(f"{h}: staged / one backward {m:.3f} [{lo:.3f}, {hi:.3f}]")
    if "continuous" in heads:
        for h in heads:
            if h == "continuous":
                continue
            for s in ("false", "true"):
                m, lo, hi = ratio_interval([a / b for a, b in zip(t[h, s], t["continuous", s])])
                print(f"{h} / continuous, staged={s}: {m:.3f} [{lo:.3f}, {hi:.3f}]")


if __name__ == "__main__":
    main()
