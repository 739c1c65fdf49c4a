"""The training-step benchmark's own smoke run: configurations in its one-process mode (the
figures themselves are ``make bench``'s, never asserted here)."""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def addv8_alone() -> dict:
    """``addv-8`` in a process of its own: 1 timed step after the 2 warm-up steps."""
    return _one("addv-8")


def _one(config: str) -> dict:
    out = subprocess.run([sys.executable, str(ROOT / "bench" / "train_step.py"), "--steps", "1", "--one", config, "1", "1"],
                         capture_output=True, text=True, cwd=ROOT, env={**os.environ, "BENCH_THREADS": "1"}, timeout=600)
    assert out.returncode == 0, out.stderr[-2000:]
    return json.loads(out.stdout.strip().splitlines()[-1])


def test_the_training_step_benchmark_runs_with_and_without_its_suffixes(addv8_alone):
    """The script's one-configuration mode, with the ``-cached``, ``-unstaged`` (one backward over
    the step), ``-recomputed`` (``loss.keep_volumes=false``) and ``-byscale`` (``loss.stage_images=0``)
    suffixes parsed off: at B = 1 an
    8-bin volume is under ``CACHE_BYTES`` either way, so each is the same step with the same loss (the
    recomputed occupancy's values are ``tests/test_volume.py``'s, the staged gradients
    ``tests/test_staged.py``'s)."""
    plain = addv8_alone
    assert plain["median_s"] > 0 and plain["peak_rss_mib"] > 0 and 0 < plain["loss"] < 10
    for suffix in ("-cached", "-unstaged", "-recomputed", "-byscale"):
        other = _one(f"addv-8{suffix}")
        assert other["median_s"] > 0 and other["peak_rss_mib"] > 0
        assert abs(other["loss"] - plain["loss"]) <= 1e-5 * plain["loss"], suffix


def test_the_training_step_benchmark_shares_a_process_only_between_rows_of_one_kind(addv8_alone):
    """``groups``: the rows whose steps interleave in one process (eager apart from compiled), and
    the rows that need a process of their own (Monodepth2, a tuned-allocator or ``CACHE_BYTES``
    setting); ``--group`` runs the shared rows' steps in one process, each row keyed by its own
    name, with the loss of ``--one``'s process after as many steps (to the random stream they share)."""
    sys.path.insert(0, str(ROOT / "bench"))
    try:
        from train_step import groups
    finally:
        sys.path.remove(str(ROOT / "bench"))
    rows = ["md2-real", "continuous", "addv-32", "continuous+compile", "addv-128-cached", "addv-32+compile", "md2-style",
            "continuous-untuned", "addv-128+nchw"]
    assert groups(rows) == [["md2-real"], ["continuous", "addv-32", "addv-128+nchw"], ["continuous+compile", "addv-32+compile"],
                            ["addv-128-cached"], ["md2-style"], ["continuous-untuned"]]
    out = subprocess.run([sys.executable, str(ROOT / "bench" / "train_step.py"), "--steps", "1", "--group", "1", "1", "addv-8", "continuous+nchw"],
                         capture_output=True, text=True, cwd=ROOT, env={**os.environ, "BENCH_THREADS": "1"}, timeout=600)
    assert out.returncode == 0, out.stderr[-2000:]
    shared = json.loads(out.stdout.strip().splitlines()[-1])
    assert set(shared) == {"addv-8", "continuous+nchw"} and all(len(r["times"]) == 1 and r["median_s"] > 0 for r in shared.values())
    # the rows share the global random stream (the tie-breaking noise), so the losses agree to 1e-3, not
    # to round-off; a wrong head would be 2 % off (continuous against addv-8 here)
    alone = addv8_alone["loss"]
    assert abs(shared["addv-8"]["loss"] - alone) <= 1e-3 * alone
    assert abs(shared["continuous+nchw"]["loss"] - alone) > 1e-2 * alone


def test_the_uncertainty_evaluation_benchmark_runs_and_prints_its_verdict():
    out = subprocess.run([sys.executable, str(ROOT / "bench" / "uncertainty_eval.py"), "--frames", "3", "--batch", "3", "--rounds", "2"],
                         capture_output=True, text=True, cwd=ROOT, env={**os.environ, "OMP_NUM_THREADS": "1"}, timeout=600)
    assert out.returncode == 0, out.stderr[-2000:]
    assert "ADDV-32, entropy+std+depth_std" in out.stdout and "target <= 1.3x: " in out.stdout and "continuous, post" in out.stdout


def test_the_benchmarks_ratio_statistics():
    """bench/timing.py: per-round ratios → median and bootstrap interval; the verdict needs the whole
    interval on one side of the target."""
    sys.path.insert(0, str(ROOT / "bench"))
    try:
        from timing import interleaved_times, ratio_interval, rotated, verdict
    finally:
        sys.path.remove(str(ROOT / "bench"))
    assert [rotated(["a", "b", "c"], r) for r in range(4)] == [["a", "b", "c"], ["b", "c", "a"], ["c", "a", "b"], ["a", "b", "c"]]
    order = []
    times = interleaved_times({n: (lambda n=n: order.append(n)) for n in "abc"}, 2)
    assert order == ["a", "b", "c", "b", "c", "a"] and {n: len(t) for n, t in times.items()} == {"a": 2, "b": 2, "c": 2}
    assert all(t >= 0 for ts in times.values() for t in ts)
    med, lo, hi = ratio_interval([1.0, 1.2, 1.1, 1.05, 1.3])
    assert med == 1.1 and 1.0 <= lo <= med <= hi <= 1.3
    assert ratio_interval([0.9] * 5) == (0.9, 0.9, 0.9)
    assert (verdict(0.9, 1.05, 1.1), verdict(1.12, 1.3, 1.1), verdict(1.0, 1.2, 1.1)) == ("met", "missed", "not resolved")


def test_the_training_step_benchmark_pools_the_rounds_of_earlier_logs():
    """``--pool``: a committed run's log, parsed, gives back the targets that run printed (the same
    per-round ratios and bootstrap, to the log's rounding of the step times to 1 ms), and two logs
    pool their rounds rather than overwrite them."""
    def targets(text: str) -> list[tuple]:
        found = re.findall(r"^  (\S+) +(step|peak RSS) +/ (\S+) +B=8: ([0-9.]+)x \[([0-9.]+), ([0-9.]+)\] over (\d+) rounds; target <= [0-9.]+x: (.+)$",
                           text, re.M)
        return [(row, what, base, rounds, verdict, tuple(float(v) for v in figures)) for row, what, base, *figures, rounds, verdict in found]

    record = ROOT / "bench" / "records" / "train_step_9rounds_shared_process.log"
    printed = targets(record.read_text())
    assert len(printed) == 6
    out = subprocess.run([sys.executable, str(ROOT / "bench" / "train_step.py"), "--pool", str(record)],
                         capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert out.returncode == 0, out.stderr[-2000:]
    pooled = targets(out.stdout)
    assert [t[:5] for t in pooled] == [t[:5] for t in printed]
    for (*_, got), (*_, want) in zip(pooled, printed):
        assert got == pytest.approx(want, abs=2e-3)
    assert f"{record}: 9 rounds, rows addv-128 addv-128+compile addv-32 addv-32+compile continuous continuous+compile md2-real" in out.stdout
    twice = subprocess.run([sys.executable, str(ROOT / "bench" / "train_step.py"), "--pool", str(record), str(record)],
                           capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert twice.returncode == 0, twice.stderr[-2000:]
    doubled = targets(twice.stdout)  # every round twice: the same medians, over 18 rounds
    assert [t[3] for t in doubled] == ["18"] * 6 and [t[5][0] for t in doubled] == [t[5][0] for t in pooled]
    not_a_log = subprocess.run([sys.executable, str(ROOT / "bench" / "train_step.py"), "--pool", str(ROOT / "README.md")],
                               capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert not_a_log.returncode != 0 and "README.md: no 'round R  CONFIG  B=...' lines" in not_a_log.stderr


def test_the_weight_gradient_benchmark_prints_every_scale_and_its_route():
    out = subprocess.run([sys.executable, str(ROOT / "bench" / "conv_backward.py"), "--rounds", "1", "--bins", "8", "64"],
                         capture_output=True, text=True, cwd=ROOT, env={**os.environ, "OMP_NUM_THREADS": "1"}, timeout=600)
    assert out.returncode == 0, out.stderr[-2000:]
    rows = [line.split() for line in out.stdout.splitlines() if line.split()[:1] in (["8"], ["64"])]
    assert [(r[0], r[1], r[-1]) for r in rows] == [(n, str(s), "product" if n == "64" else "nchw_copies") for n in ("8", "64") for s in range(4)]


def test_the_occupancy_benchmark_prints_each_mask():
    out = subprocess.run([sys.executable, str(ROOT / "bench" / "occupancy.py"), "--rounds", "1", "--batch", "1", "--size", "16", "24"],
                         capture_output=True, text=True, cwd=ROOT, env={**os.environ, "OMP_NUM_THREADS": "1"}, timeout=600)
    assert out.returncode == 0, out.stderr[-2000:]
    assert [line.split(":")[0] for line in out.stdout.splitlines()] == ["kept 0.50", "kept 0.85", "kept 0.95"]
