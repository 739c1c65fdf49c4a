"""Benchmark: the training step at the shapes people train at, for the continuous head, ADDV-32 and
ADDV-128, against an earlier commit in the same rounds.

    python bench/train_step.py                               # this checkout, every shape and head
    python bench/train_step.py --baseline ac690e3 --rounds 5 # and that commit, interleaved
    python bench/train_step.py --train                       # also `make train` (the main job), once per version

Shapes (height x width x batch): the main job's 64x192x4, 96x320x8, 416x128x8 (Monodepth2's) and the
paper's 640x192x12. Each row (shape, head, version) runs in a process of its own
(``bench/step_worker.py``: the version's own config and execution defaults, random frames), once per
round, the rows' order rotated from round to round; ``--baseline REV`` times a git worktree of that
commit (``bench/results/worktree-<sha>``, made on first use) through ``PYTHONPATH`` with this
environment's packages. Figures are medians over rounds with bootstrap 95 % intervals of per-round
ratios (:mod:`timing`): against the baseline (target: median <= 1.00, upper end <= 1.05) and of a
discrete head against the continuous one of the same version (targets 1.10 for N = 32, 1.25 for
N = 128), and the processes' peak RSS. Prints figures; asserts nothing.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import statistics
import subprocess
import sys
import time
from pathlib import Path

from timing import cpu_name, load_average, ratio_interval, rotated, verdict  # noqa: E402  (bench/, beside this file)

ROOT = Path(__file__).resolve().parents[1]
SHAPES = ["64x192x4", "96x320x8", "128x416x8", "192x640x12"]
HEADS = ["continuous", "addv-32", "addv-128"]
#: discrete head -> (yardstick, target ratio of their steps)
HEAD_TARGETS = {"addv-32": ("continuous", 1.10), "addv-128": ("continuous", 1.25)}
BASELINE_TARGET = (1.00, 1.05)  # median, upper end of the interval
ROUND_LINE = re.compile(r"^  round (\d+) (\S+) (\S+) (\S+): step ([\d.]+) s, rss (\d+) MiB$")


def worktree(rev: str) -> Path:
    """``src/`` of a detached git worktree of ``rev`` (made once, under ``bench/results/``)."""
    sha = subprocess.run(["git", "rev-parse", "--verify", f"{rev}^{{commit}}"], cwd=ROOT, capture_output=True, text=True, check=True).stdout.strip()
    path = ROOT / "bench" / "results" / f"worktree-{sha[:10]}"
    if not (path / "src" / "depthbins").is_dir():
        path.parent.mkdir(parents=True, exist_ok=True)
        subprocess.run(["git", "worktree", "add", "--detach", str(path), sha], cwd=ROOT, check=True, capture_output=True)
    return path / "src"


def run_row(src: Path, head: str, shape: str, steps: int, overrides: tuple[str, ...] = ()) -> dict:
    """One process of ``bench/step_worker.py`` over the depthbins in ``src`` (with config ``overrides``)."""
    height, width, batch = (int(v) for v in shape.split("x"))
    name, _, bins = head.partition("-")
    cmd = [sys.executable, str(ROOT / "bench" / "step_worker.py"), f"--head={name}", f"--bins={bins or 32}", f"--height={height}",
           f"--width={width}", f"--batch={batch}", f"--steps={steps}", *(f"--override={o}" for o in overrides)]
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(src), os.environ.get("PYTHONPATH", "")]).rstrip(os.pathsep), WANDB_MODE="offline")
    out = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=3600)
    if out.returncode != 0:
        raise RuntimeError(f"{head} {shape} ({src}) failed:\n{out.stderr[-3000:]}")
    result = json.loads(out.stdout.strip().splitlines()[-1])
    if not result["src"].startswith(str(src)):
        raise RuntimeError(f"the worker imported {result['src']}, not the depthbins in {src}")
    return result


def round_line(r: int, version: str, shape: str, head: str, step_s: float, rss: float) -> str:
    return f"  round {r} {version} {shape} {head}: step {step_s:.3f} s, rss {rss:.0f} MiB"


def paired(a: dict, b: dict) -> list[float]:
    """``a / b`` of the rounds both ran (``{round: value}`` each; a pooled round is ``(log, round)``)."""
    return [a[k] / b[k] for k in a if k in b]


def report(times: dict, rss: dict, versions: list[str], shapes: list[str], heads: list[str]) -> None:
    """The tables: per shape and head, this checkout's step (and steps/s), its ratio to each
    baseline's, its ratio to the continuous head's (each ratio of the same round), its peak RSS and
    its ratio to each baseline's. ``times`` and ``rss``: ``{(version, shape, head): {round: value}}``."""
    this, bases = versions[0], versions[1:]
    print(f"\nMedian [bootstrap 95 % interval] over {len(times[(this, shapes[0], heads[0])])} rounds; load {load_average()}")
    head = f"{'shape':>11} {'head':>10} | {'step s':>7} {'steps/s':>7} | " + " | ".join(f"{'vs ' + b:>28}" for b in bases)
    print(head + f" | {'vs continuous':>28} | {'RSS MiB':>7} " + " ".join(f"{'vs ' + b:>12}" for b in bases))
    for shape in shapes:
        for name in heads:
            if (this, shape, name) not in times:
                continue
            mine = times[(this, shape, name)]
            step = statistics.median(mine.values())
            cells = [f"{shape:>11} {name:>10} | {step:7.2f} {1 / step:7.3f}"]
            for base in bases:
                if (base, shape, name) not in times:  # pooled logs: a version that did not run this row
                    cells.append(f"{'—':>28}")
                    continue
                med, lo, hi = ratio_interval(paired(mine, times[(base, shape, name)]))
                ok = "met" if med <= BASELINE_TARGET[0] and hi <= BASELINE_TARGET[1] else verdict(lo, hi, BASELINE_TARGET[1])
                cells.append(f"{med:.3f} [{lo:.3f}, {hi:.3f}] {ok:>12}")
            if name in HEAD_TARGETS and (this, shape, HEAD_TARGETS[name][0]) in times:
                yard, target = HEAD_TARGETS[name]
                med, lo, hi = ratio_interval(paired(mine, times[(this, shape, yard)]))
                cells.append(f"{med:.3f} [{lo:.3f}, {hi:.3f}] {verdict(lo, hi, target):>12}")
            else:
                cells.append(f"{'':>28}")
            peak = rss[(this, shape, name)]
            cells.append(f"{statistics.median(peak.values()):7.0f} " + " ".join(
                f"{statistics.median(paired(peak, rss[(base, shape, name)])):12.3f}" if (base, shape, name) in rss else f"{'—':>12}"
                for base in bases))
            print(" | ".join(cells))


def parse_rounds(text: str) -> tuple[dict, dict]:
    """The step times and peak RSS of a log this script printed, ``{(version, shape, head): {round:
    value}}`` (to pool or re-report runs)."""
    times: dict = {}
    rss: dict = {}
    for line in text.splitlines():
        m = ROUND_LINE.match(line)
        if m:
            key, r = (m.group(2), m.group(3), m.group(4)), int(m.group(1))
            times.setdefault(key, {})[r] = float(m.group(5))
            rss.setdefault(key, {})[r] = float(m.group(6))
    return times, rss


def time_main_job(src: Path, label: str) -> None:
    """``make train`` (the main job, ``depthbins-train`` with its defaults) over the depthbins in ``src``:
    its wall time and training steps per second (from the run's ``status.json``)."""
    import tempfile

    with tempfile.TemporaryDirectory() as tmp:
        env = dict(os.environ, PYTHONPATH=str(src), WANDB_MODE="offline", WANDB_SILENT="true")
        cmd = [sys.executable, "-m", "depthbins.cli.train", "logger=csv", f"hydra.run.dir={tmp}/run"]
        t0 = time.perf_counter()
        out = subprocess.run(cmd, capture_output=True, text=True, env=env, cwd=ROOT, timeout=7200)
        wall = time.perf_counter() - t0
        if out.returncode != 0:
            print(f"  make train ({label}) failed: {out.stderr[-1500:]}")
            return
        status = json.loads((Path(tmp) / "run" / "status.json").read_text())
        steps = int(status.get("global_step") or 0)
        print(f"  make train ({label}): {wall:.0f} s wall, {steps} steps, {steps / wall:.2f} steps/s over the whole job", flush=True)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--steps", type=int, default=3, help="timed steps per process (after one warm-up step)")
    ap.add_argument("--shapes", default=",".join(SHAPES))
    ap.add_argument("--heads", default=",".join(HEADS))
    ap.add_argument("--baseline", action="append", default=[],
                    help="a commit to time in the same rounds (e.g. ac690e3), optionally with config overrides (REV+key=value+…); repeatable")
    ap.add_argument("--variant", action="append", default=[], help="this checkout with config overrides (key=value+…), as one more version; repeatable")
    ap.add_argument("--train", action="store_true", help="also time `make train` once per version")
    ap.add_argument("--pool", nargs="*", default=None, help="report the rounds of earlier logs instead of running")
    args = ap.parse_args()
    shapes, heads = args.shapes.split(","), args.heads.split(",")
    if args.pool:
        times, rss = {}, {}
        for i, path in enumerate(args.pool):
            t, r = parse_rounds(Path(path).read_text())
            if not t:
                raise SystemExit(f"{path}: no round lines of bench/train_step.py in it")
            for k in t:  # a round of one log pairs only with the same round of that log
                times.setdefault(k, {}).update({(i, n): v for n, v in t[k].items()})
                rss.setdefault(k, {}).update({(i, n): v for n, v in r[k].items()})
        versions = list(dict.fromkeys(k[0] for k in times))
        shapes = [s for s in shapes if any(k[1] == s for k in times)]  # the rows the logs hold
        heads = [h for h in heads if any(k[2] == h for k in times)]
        report(times, rss, versions, shapes, heads)
        return
    versions = {"this": ROOT / "src"}
    for rev in args.baseline:
        versions[rev] = worktree(rev.split("+")[0])
    for variant in args.variant:
        versions[f"this+{variant}"] = ROOT / "src"
    overrides = {v: tuple(v.split("+")[1:]) for v in versions}
    rows = [(v, s, h) for s in shapes for h in heads for v in versions]
    print(f"Training steps: {len(rows)} rows x {args.rounds} rounds, {args.steps} timed steps a process; load {load_average()}; CPU {cpu_name()}", flush=True)
    times: dict = {row: {} for row in rows}
    rss: dict = {row: {} for row in rows}
    for r in range(args.rounds):
        for version, shape, head in rotated(rows, r):
            result = run_row(versions[version], head, shape, args.steps, overrides[version])
            times[(version, shape, head)][r] = statistics.median(result["step_s"])
            rss[(version, shape, head)][r] = result["rss_mib"]
            print(round_line(r + 1, version, shape, head, times[(version, shape, head)][r], result["rss_mib"]), flush=True)
    if args.rounds:
        report(times, rss, list(versions), shapes, heads)
    if args.train:
        print("\nThe main job (make train):")
        for version, src in versions.items():
            time_main_job(src, version)


if __name__ == "__main__":
    main()
