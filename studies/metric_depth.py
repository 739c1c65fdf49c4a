"""Metric depth from monocular video: the main job with velocity supervision against without it.

    python -m studies.metric_depth --seeds 0 --out studies/records/metric_depth/main.json
    python -m studies.metric_depth --seeds 0 trainer.max_steps=2        # a smoke run

For each seed, two runs of the real entry point at the main job's size (``depthbins-train``'s
defaults: synthetic KITTI-format data, ADDV-32, 64×192, batch 4, 516 steps):

- ``mv``: ``supervision=mv`` (the OXTS distances, ``loss.velocity_weight``);
- ``m``: ``supervision=m data.motion=true`` (the same batches, the velocity term logged, weight 0);

then ``depthbins-eval scaling=none`` on each checkpoint, which prints and records both the unscaled
and the median-scaled metrics and the per-image median ratio. The table says, per run, the median
ratio (mean ± std over the test images; 1 = metres), the unscaled and the median-scaled Abs Rel and
their quotient; the issue's targets are a ratio within [0.9, 1.1] and a quotient ≤ 1.1 for ``mv``.
Extra arguments are Hydra overrides for every run.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
BIN = Path(sys.executable).parent
VARIANTS = {"mv": ["supervision=mv"], "m": ["supervision=m", "data.motion=true"]}


def run(variant: str, seed: int, out_dir: Path, overrides: list[str], env: dict) -> dict:
    """One training and its evaluation; returns the row."""
    run_dir = out_dir / f"{variant}_seed{seed}"
    t0 = time.perf_counter()
    cmd = [str(BIN / "depthbins-train"), *VARIANTS[variant], f"seed={seed}", "logger=csv", "test=false", f"hydra.run.dir={run_dir}", *overrides]
    trained = subprocess.run(cmd, capture_output=True, text=True, env=env)
    if trained.returncode:
        sys.exit(f"metric_depth: {' '.join(cmd)} failed:\n{trained.stderr[-3000:]}")
    seconds = time.perf_counter() - t0
    ckpt = run_dir / "checkpoints" / "last.ckpt"
    data = [o for o in overrides if o.startswith("data.") or o.startswith("paths.")]
    scored = subprocess.run([str(BIN / "depthbins-eval"), f"ckpt_path={ckpt}", "scaling=none", "uncertainty=none", *data], capture_output=True, text=True, env=env)
    if scored.returncode:
        sys.exit(f"metric_depth: evaluating {ckpt} failed:\n{scored.stderr[-3000:]}")
    metrics = json.loads((ckpt.parent / "last.eval" / "metrics.json").read_text())["metrics"]
    unscaled, median = metrics["test/abs_rel"], metrics["test/median_scaled/abs_rel"]
    return {"variant": variant, "seed": seed, "train_seconds": round(seconds, 1), "ratio_mean": metrics["test/ratio_mean"],
            "ratio_std": metrics["test/ratio_std"], "abs_rel_unscaled": unscaled, "abs_rel_median_scaled": median,
            "unscaled_over_median": unscaled / median, "rmse_unscaled": metrics["test/rmse"], "rmse_median_scaled": metrics["test/median_scaled/rmse"],
            "images": int(metrics["test/count"]), "run_dir": str(run_dir)}


def table(rows: list[dict]) -> str:
    heads = ["run", "seed", "median ratio", "AbsRel unscaled", "AbsRel median-scaled", "unscaled / median", "RMSE unscaled", "RMSE median-scaled"]
    lines = [" | ".join(heads), " | ".join("---" for _ in heads)]
    for r in rows:
        lines.append(" | ".join([r["variant"], str(r["seed"]), f"{r['ratio_mean']:.3f} ± {r['ratio_std']:.3f}", f"{r['abs_rel_unscaled']:.3f}",
                                 f"{r['abs_rel_median_scaled']:.3f}", f"{r['unscaled_over_median']:.2f}", f"{r['rmse_unscaled']:.2f}",
                                 f"{r['rmse_median_scaled']:.2f}"]))
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seeds", default="0")
    ap.add_argument("--variants", default="mv,m")
    ap.add_argument("--out-dir", default=None, help="run folders (default: logs/metric_depth/<time>)")
    ap.add_argument("--out", default=None, help="a JSON record of the rows and the command")
    ap.add_argument("overrides", nargs="*", help="Hydra overrides for every run")
    args = ap.parse_args()
    out_dir = Path(args.out_dir or ROOT / "logs" / "metric_depth" / time.strftime("%Y-%m-%d_%H-%M-%S"))
    env = {**os.environ, "WANDB_MODE": "offline"}
    rows = [run(v, int(s), out_dir, list(args.overrides), env) for s in args.seeds.split(",") for v in args.variants.split(",")]
    text = table(rows)
    print(text)
    for r in rows:
        if r["variant"] == "mv":
            ok = 0.9 <= r["ratio_mean"] <= 1.1 and r["unscaled_over_median"] <= 1.1
            print(f"mv seed {r['seed']}: ratio {r['ratio_mean']:.3f} (target [0.9, 1.1]), unscaled / median {r['unscaled_over_median']:.2f} (target <= 1.1): "
                  + ("met" if ok else "missed"))
    if args.out:
        Path(args.out).parent.mkdir(parents=True, exist_ok=True)
        Path(args.out).write_text(json.dumps({"command": " ".join(["python -m studies.metric_depth", *sys.argv[1:]]), "rows": rows, "table": text}, indent=2) + "\n")


if __name__ == "__main__":
    main()
