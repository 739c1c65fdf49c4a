"""The benchmarks' own smoke runs: the training-step bench on a tiny shape, against a baseline in a
worktree, and its report from a log (the figures themselves are ``make bench``'s, never asserted)."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
BENCH = ROOT / "bench"


def _bench_module(name: str):
    sys.path.insert(0, str(BENCH))
    try:
        return __import__(name)
    finally:
        sys.path.remove(str(BENCH))


def test_the_step_worker_times_the_checkout_it_is_pointed_at():
    train_step = _bench_module("train_step")
    result = train_step.run_row(ROOT / "src", "addv-8", "64x96x1", 1)
    assert len(result["step_s"]) == 1 and result["step_s"][0] > 0 and result["rss_mib"] > 0
    assert len(result["rss_now_mib"]) == 1 and 0 < result["rss_now_mib"][0] <= result["rss_mib"] + 1  # VmRSS now, under its peak
    assert result["src"].startswith(str(ROOT / "src"))


def test_the_training_step_bench_runs_its_rounds_and_reports_them_again_from_its_log(tmp_path):
    out = subprocess.run([sys.executable, str(BENCH / "train_step.py"), "--rounds", "1", "--steps", "1", "--shapes", "64x96x1",
                          "--heads", "continuous,addv-8"], capture_output=True, text=True, cwd=ROOT, timeout=900)
    assert out.returncode == 0, out.stderr[-2000:]
    rounds = [line for line in out.stdout.splitlines() if line.startswith("  round ")]
    assert len(rounds) == 2 and {line.split()[2] for line in rounds} == {"this"}
    assert "64x96x1   addv-8" in out.stdout or "64x96x1     addv-8" in out.stdout
    log = tmp_path / "bench.log"
    log.write_text(out.stdout)
    train_step = _bench_module("train_step")
    times, rss = train_step.parse_rounds(out.stdout)
    assert set(times) == {("this", "64x96x1", "continuous"), ("this", "64x96x1", "addv-8")} and all(len(v) == 1 for v in times.values())
    again = subprocess.run([sys.executable, str(BENCH / "train_step.py"), "--pool", str(log), "--shapes", "64x96x1", "--heads", "continuous,addv-8"],
                           capture_output=True, text=True, cwd=ROOT, timeout=300)
    assert again.returncode == 0 and "over 1 rounds" in again.stdout, again.stderr[-2000:]
    not_a_log = tmp_path / "other.txt"
    not_a_log.write_text("nothing here\n")
    refused = subprocess.run([sys.executable, str(BENCH / "train_step.py"), "--pool", str(not_a_log)], capture_output=True, text=True, cwd=ROOT, timeout=300)
    assert refused.returncode != 0 and f"{not_a_log}: no round lines" in refused.stderr


def test_the_stage_size_bench_times_each_size_in_one_process():
    out = subprocess.run([sys.executable, str(BENCH / "stage_size.py"), "--head", "addv-8", "--shape", "64x96x2", "--sizes", "1,2,0", "--reps", "2"],
                         capture_output=True, text=True, cwd=ROOT, timeout=600)
    assert out.returncode == 0, out.stderr[-2000:]
    lines = out.stdout.splitlines()
    assert [line.split(":")[0] for line in lines] == [f"addv-8 64x96x2 images a stage {s}" for s in ("1", "2", "off")]
    assert lines[0].endswith("/ 1: 1.000 [1.000, 1.000]")


def test_the_head_ratio_bench_times_every_head_in_one_process_against_the_first():
    out = subprocess.run([sys.executable, str(BENCH / "head_ratio.py"), "--heads", "continuous,addv-8,addv-32+discretization.logits_kernel=1",
                          "--shapes", "64x96x2,64x128x1",
                          "--rounds", "2", "--warmup", "1"], capture_output=True, text=True, cwd=ROOT, timeout=600)
    assert out.returncode == 0, out.stderr[-2000:]
    lines = out.stdout.splitlines()
    assert lines[0].startswith("Training step, heads alternated in one process, 2 rounds; ")
    assert [line for line in lines if not line.startswith(" ")] == [lines[0], "96x64 B 2", "128x64 B 1"]
    rows = [line.split() for line in lines if line.startswith(" ")]
    assert [row[0] for row in rows] == ["continuous", "addv-8", "addv-32+discretization.logits_kernel=1"] * 2  # a head with an override of its own
    for line in lines[2:5]:
        assert re.fullmatch(r"  \S+ +step [\d.]+ s", line.split("  /")[0])
    assert "/" not in lines[2] and "≤" not in lines[3]  # the yardstick has no ratio, 8 bins no target
    assert re.search(r"/ continuous [\d.]+ \[[\d.]+, [\d.]+\]  ≤ 1\.10: (met|missed|not resolved)$", lines[4]), lines[4]


def test_the_flop_bench_counts_more_for_more_bins_and_twice_as_many_for_twice_the_batch():
    out = subprocess.run([sys.executable, str(BENCH / "flops.py"), "--heads", "continuous,addv-8,addv-16", "--shapes", "64x96x1,64x96x2"],
                         capture_output=True, text=True, cwd=ROOT, timeout=600)
    assert out.returncode == 0, out.stderr[-2000:]
    rows = [re.findall(r"(\S+) ([\d.]+) \(([\d.]+)\)", line) for line in out.stdout.splitlines()[1:]]
    assert [[head for head, _, _ in row] for row in rows] == [["continuous", "addv-8", "addv-16"]] * 2
    one, two = ([float(n) for _, n, _ in row] for row in rows)
    assert one[0] < one[1] < one[2] and [float(r) for _, _, r in rows[0]][0] == 1.0
    assert two == pytest.approx([2 * n for n in one], rel=1e-3)  # every product in the step scales with the batch


def test_pooled_logs_pair_each_round_only_with_the_same_round_of_its_own_log(tmp_path):
    line = "  round {r} this 64x192x4 {head}: step {t:.3f} s, rss 1000 MiB\n"
    first = tmp_path / "first.log"  # the continuous head alone, on a slow day
    first.write_text("".join(line.format(r=r, head="continuous", t=1.0) for r in (1, 2)))
    second = tmp_path / "second.log"  # both heads, on a fast one
    second.write_text("".join(line.format(r=r, head=h, t=t) for r in (1, 2) for h, t in (("continuous", 0.5), ("addv-32", 0.55))))
    out = subprocess.run([sys.executable, str(BENCH / "train_step.py"), "--pool", str(first), str(second)], capture_output=True, text=True, cwd=ROOT, timeout=300)
    assert out.returncode == 0, out.stderr[-2000:]
    addv = next(row for row in out.stdout.splitlines() if "addv-32 |" in row)
    assert "1.100 [1.100, 1.100]" in addv, out.stdout  # its own rounds' continuous step, not the first log's
    assert "over 4 rounds" in out.stdout and "192x640x12" not in out.stdout  # only the rows the logs hold


def test_a_baseline_is_a_worktree_of_its_commit():
    train_step = _bench_module("train_step")
    head = subprocess.run(["git", "rev-parse", "HEAD"], cwd=ROOT, capture_output=True, text=True)
    if head.returncode != 0:  # not a git checkout (an sdist)
        return
    src = train_step.worktree("HEAD")
    assert (src / "depthbins" / "__init__.py").is_file() and head.stdout.strip()[:10] in str(src)
    assert train_step.worktree("HEAD") == src  # made once
