"""What every benchmark here shares: figures that hold on a machine whose speed drifts.

The configurations run interleaved (each once per round, the order rotated), a figure is the median
over rounds of a *per-round ratio* (a row over its yardstick in the same round), and its 95 %
interval is a bootstrap over the rounds; a target is "met" only when the whole interval is under it,
"missed" when the whole interval is over it, and otherwise "not resolved".
"""

from __future__ import annotations

import os
import platform
import statistics
import time
from pathlib import Path

import numpy as np


def rotated(names: list, round_index: int) -> list:
    """Round ``r``'s order: the list rotated by ``r`` (each configuration leads once in turn)."""
    k = round_index % len(names) if names else 0
    return names[k:] + names[:k]


def ratio_interval(ratios, n_boot: int = 4000, seed: int = 1) -> tuple[float, float, float]:
    """``(median, low, high)``: the median of the per-round ratios and its bootstrap 95 % interval."""
    r = np.asarray(ratios, dtype=np.float64)
    boot = np.median(np.random.default_rng(seed).choice(r, (n_boot, r.size)), axis=1)
    lo, hi = np.percentile(boot, [2.5, 97.5])
    return float(np.median(r)), float(lo), float(hi)


def verdict(low: float, high: float, target: float) -> str:
    """``met`` (the interval is at or under ``target``), ``missed`` (wholly over) or ``not resolved``."""
    return "met" if high <= target else "missed" if low > target else "not resolved"


def head_overrides(row: str) -> list[str]:
    """The config overrides of a benchmark row's head: ``addv-<N>…`` is ADDV with N bins (the config's
    τ), every other row (``continuous``, ``md2-style``, ``nets-only``) the continuous head."""
    if row.startswith("addv-"):
        return ["discretization=addv", f"bins={row.split('-')[1]}"]
    return ["discretization=continuous"]


def load_average() -> str:
    return " ".join(f"{v:.2f}" for v in os.getloadavg())


def cpu_name() -> str:
    """The CPU's model name, its cores and whether it has AVX-512 (``/proc/cpuinfo``): the ratios of
    the CPU routes depend on it, so every log names the CPU it ran on."""
    try:
        info = Path("/proc/cpuinfo").read_text()
    except OSError:
        return platform.processor() or platform.machine()
    name = next((line.split(":", 1)[1].strip() for line in info.splitlines() if line.startswith("model name")), platform.machine())
    flags = next((line.split(":", 1)[1].split() for line in info.splitlines() if line.startswith("flags")), [])
    return f"{name}, {os.cpu_count()} cores{', AVX-512' if 'avx512f' in flags else ''}"


def interleaved_times(calls: dict, rounds: int, report: bool = False) -> dict[str, list[float]]:
    """Seconds of each of ``calls`` (name -> function), one call of each per round in the rotated
    order, ``rounds`` rounds (no warm-up: call them first); with ``report`` one line per round."""
    times: dict[str, list[float]] = {name: [] for name in calls}
    for r in range(rounds):
        for name in rotated(list(calls), r):
            t0 = time.perf_counter()
            calls[name]()
            times[name].append(time.perf_counter() - t0)
        if report:
            print(f"  round {r + 1} " + ", ".join(f"{name} {t[-1]:.3f} s" for name, t in times.items()), flush=True)
    return times


def median_call_time(fn, steps: int = 3) -> float:
    """Seconds: the median of ``steps`` timed calls of ``fn`` after one untimed warm-up call."""
    fn()
    times = []
    for _ in range(steps):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)
