"""Benchmark: ``depthbins-eval`` end to end on 697 full-size KITTI-format frames at 416x128.

What a user runs on the Eigen test split, on this machine: the real entry point in a subprocess
(start-up, checkpoint loading, ``gt_depths.npz``, JPEG decoding and resizing in the loader workers,
the network, the per-image protocol against full-size sparse maps, the JSON/CSV files).

The first call writes a synthetic tree at KITTI's full size (4 drives x 20 frames over the three
synthetic dates, about a minute) and a 697-line test list cycling over its 54 test frames with its
``gt_depths.npz``, then trains each strategy for two steps at 416x128 to get a checkpoint (the time
does not depend on the weights). Later calls reuse them. Prints figures.

Usage: python bench/eval_e2e.py [--root data/bench_eval_kitti] [--strategies continuous addv] [eval overrides, e.g. precision=bf16-mixed]
"""

from __future__ import annotations

import argparse
import itertools
import json
import os
import re
import subprocess
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
BIN = Path(sys.executable).parent
ENV = dict(os.environ, WANDB_MODE="offline", WANDB_SILENT="true", HYDRA_FULL_ERROR="1", PYTHONUNBUFFERED="1")


def make_tree(root: Path, frames: int) -> Path:
    from depthbins.data.kitti.ground_truth import export_gt_depths
    from depthbins.data.kitti.splits import read_split_file, write_split_file
    from depthbins.data.synthetic.generator import SynthConfig, generate_dataset

    split_dir = root / f"eigen{frames}"
    if (split_dir / "gt_depths.npz").is_file():
        return split_dir
    if not (root / "splits" / "test_files.txt").is_file():
        t0 = time.perf_counter()
        generate_dataset(SynthConfig(root=str(root), drives=4, frames=20, test_drives=3, test_stride=1, image_scale=1.0, azimuth_step=0.35))
        print(f"wrote the full-size synthetic tree {root} in {time.perf_counter() - t0:.0f} s")
    test = read_split_file(root / "splits" / "test_files.txt")
    entries = list(itertools.islice(itertools.cycle(test), frames))
    split_dir.mkdir(parents=True, exist_ok=True)
    for name in ("train_files.txt", "val_files.txt"):
        (split_dir / name).write_text((root / "splits" / name).read_text())
    write_split_file(split_dir / "test_files.txt", entries)
    export_gt_depths(root, entries, split_dir / "gt_depths.npz", force=True)
    print(f"{split_dir}: {len(entries)} test lines over {len(test)} distinct frames")
    return split_dir


def make_checkpoint(root: Path, split_dir: Path, strategy: str) -> Path:
    run_dir = root / "runs" / strategy
    ckpt = run_dir / "checkpoints" / "last.ckpt"
    if ckpt.is_file():
        return ckpt
    cmd = [str(BIN / "depthbins-train"), "debug=fast", f"discretization={strategy}", "data=kitti", f"data.root={root}", f"data.split_dir={split_dir}",
           "data.height=128", "data.width=416", "test=false", f"hydra.run.dir={run_dir}"]
    out = subprocess.run(cmd, capture_output=True, text=True, env=ENV)
    if out.returncode != 0:
        sys.exit(f"training a {strategy} checkpoint failed:\n{out.stderr[-3000:]}")
    return ckpt


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--root", type=Path, default=REPO / "data" / "bench_eval_kitti")
    ap.add_argument("--frames", type=int, default=697)
    ap.add_argument("--strategies", nargs="+", default=["continuous", "addv"])
    ap.add_argument("overrides", nargs="*", help="extra depthbins-eval overrides, e.g. precision=bf16")
    args = ap.parse_args()
    # key=value words are overrides wherever they stand (nargs="+" would fold them into --strategies)
    args.overrides = [a for a in args.strategies if "=" in a] + args.overrides
    args.strategies = [a for a in args.strategies if "=" not in a]
    split_dir = make_tree(args.root.resolve(), args.frames)
    print(f"depthbins-eval, {args.frames} frames (375x1242 JPEG -> 416x128), {os.cpu_count()} CPUs, overrides {args.overrides or 'none'}")
    for strategy in args.strategies:
        ckpt = make_checkpoint(args.root.resolve(), split_dir, strategy)
        cmd = [str(BIN / "depthbins-eval"), f"ckpt_path={ckpt}", "data=kitti", f"data.root={args.root.resolve()}", f"data.split_dir={split_dir}", *args.overrides]
        t0 = time.perf_counter()
        out = subprocess.run(cmd, capture_output=True, text=True, env=ENV)
        wall = time.perf_counter() - t0
        if out.returncode != 0:
            sys.exit(f"depthbins-eval failed:\n{out.stderr[-3000:]}")
        inner = re.search(r"\(([\d.]+) s\):", out.stdout)
        written = re.search(r"wrote (\S+metrics\.json)", out.stdout)
        abs_rel = json.loads(Path(written.group(1)).read_text())["metrics"]["test/abs_rel"]
        print(f"  {strategy:<11} wall {wall:5.1f} s (process start to exit); test loop {float(inner.group(1)) if inner else float('nan'):5.1f} s; abs_rel {abs_rel:.5f}")


if __name__ == "__main__":
    main()
