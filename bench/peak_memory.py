"""The training step's peak of live tensors per head and staging, from ``torch.profiler``'s memory
events: one step after a warm-up step (B = 8, 416x128, the job's models from conf/, fused Adam,
allocator tuned), the running sum of the allocations and frees it records, its maximum above the
step's start and the allocation event at which it is reached. Unlike peak RSS, which moves by
±150 MiB between processes of one configuration (glibc's arenas), this is the same from run to run.
Prints figures; asserts nothing.

    python bench/peak_memory.py [continuous,addv-128] [one,scales,images]
"""

from __future__ import annotations

import sys

from depthbins.app.perf import tune_allocator

tune_allocator()
import torch  # noqa: E402
from torch.profiler import ProfilerActivity, profile  # noqa: E402

from staged_ab import STAGINGS  # noqa: E402  (bench/, beside this file)
from step_profile import build, training_step  # noqa: E402


def peak_live(step) -> tuple[float, int, int]:
    """``(peak MB above the step's start, the event it is reached at, events)`` of one profiled step."""
    with profile(activities=[ProfilerActivity.CPU], profile_memory=True) as prof:
        step()
    events = [(e.time_range.start, e.cpu_memory_usage if e.name == "[memory]" else e.self_cpu_memory_usage) for e in prof.events()]
    events = sorted((t, m) for t, m in events if m)
    live = peak = 0
    at = 0
    for i, (_, m) in enumerate(events):
        live += m
        if live > peak:
            peak, at = live, i
    return peak / 2**20, at, len(events)


def main() -> None:
    heads = (sys.argv[1] if len(sys.argv) > 1 else "continuous,addv-128").split(",")
    stagings = (sys.argv[2] if len(sys.argv) > 2 else "one,scales,images").split(",")
    for staging in stagings:
        for head in heads:
            step = training_step(build(head, 8, False, extra=STAGINGS[staging]))
            step()  # warm-up
            peak, at, n = peak_live(step)
            print(f"{head:12s} {staging:7s} peak live tensors {peak:6.0f} MB above the step's start (event {at} of {n})", flush=True)
            del step


if __name__ == "__main__":
    main()
