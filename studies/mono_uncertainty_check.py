"""Check: depthbins' AUSE/AURG against mono-uncertainty's own ``compute_aucs`` on the same predictions.

``depthbins-eval save_predictions=true uncertainty=…`` writes ``disps.npy`` and one
``uncertainty_<source>.npy`` per source beside ``metrics.json``. This script scores those files with
the functions of Poggi et al.'s repository (mattpoggi/mono-uncertainty, ``evaluate.py``:
``compute_eigen_errors_v2`` and ``compute_aucs``, taken from a checkout you point it at and run as
they are), after Monodepth2's own resize, Eigen crop, median scaling and clamping, and compares the
means over images with what ``metrics.json`` recorded. Their script reads its predictions from 16-bit
PNGs; here the float arrays are used, so that the comparison tests the protocol, not the rounding.

Usage:
    python -m studies.mono_uncertainty_check --eval-dir <ckpt>.eval --split-dir <split> [--mono-uncertainty DIR] [--no-median-scaling]
"""

from __future__ import annotations

import argparse
import ast
import json
import os
import sys
import types
from pathlib import Path

import cv2
import numpy as np



def their_functions(repo: Path) -> dict:
    """``compute_eigen_errors_v2``, ``compute_aucs`` and ``uncertainty_metrics`` from their evaluate.py
    (only those definitions are executed: the file's imports need their Monodepth2 checkout)."""
    source = (repo / "evaluate.py").read_text()
    # the file as a whole does not parse on Python 3 (tabs mixed with spaces in its evaluate());
    # the two functions and the metric list do: cut them out as text
    start, end = source.index("uncertainty_metrics = "), source.index("def evaluate(")
    head = source[start:source.index("\n", start)]
    body = source[source.index("def compute_eigen_errors_v2("):end]
    keep = ast.parse(head + "\n" + body).body
    numpy = types.SimpleNamespace(**{k: getattr(np, k) for k in dir(np) if not k.startswith("__")})
    if not hasattr(numpy, "trapz"):
        numpy.trapz = np.trapezoid  # NumPy 2 renamed it; the same formula
    namespace = {"np": numpy}
    exec(compile(ast.Module(body=keep, type_ignores=[]), str(repo / "evaluate.py"), "exec"), namespace)
    return namespace


def main() -> None:
    from depthbins.data.kitti.ground_truth import load_gt_depths
    from depthbins.metrics.depth_errors import EVAL_MAX_DEPTH, EVAL_MIN_DEPTH, GARG_CROP

    ap = argparse.ArgumentParser()
    ap.add_argument("--eval-dir", required=True, type=Path)
    ap.add_argument("--split-dir", required=True, type=Path)
    ap.add_argument("--mono-uncertainty", type=Path, default=os.environ.get("MONO_UNCERTAINTY_DIR"))
    ap.add_argument("--no-median-scaling", action="store_true")
    ap.add_argument("--tolerance", type=float, default=1e-4)
    args = ap.parse_args()
    if args.mono_uncertainty is None:
        sys.exit("pass --mono-uncertainty DIR (a checkout of mattpoggi/mono-uncertainty) or set MONO_UNCERTAINTY_DIR")
    theirs = their_functions(args.mono_uncertainty)
    metrics = json.loads((args.eval_dir / "metrics.json").read_text())["metrics"]
    disps = np.load(args.eval_dir / "disps.npy")
    gts = load_gt_depths(args.split_dir / "gt_depths.npz")
    sources = sorted(p.stem[len("uncertainty_"):] for p in args.eval_dir.glob("uncertainty_*.npy"))
    worst = 0.0
    print(f"{args.eval_dir}: {len(disps)} images, sources {', '.join(sources)}; mono-uncertainty at {args.mono_uncertainty}")
    for source in sources:
        uncertainty = np.load(args.eval_dir / f"uncertainty_{source}.npy")
        scores = {m: [] for m in theirs["uncertainty_metrics"]}
        for disp, unc, gt in zip(disps, uncertainty, gts):
            h, w = gt.shape
            pred = 1 / cv2.resize(disp, (w, h))
            unc = cv2.resize(unc, (w, h))
            mask = (gt > EVAL_MIN_DEPTH) & (gt < EVAL_MAX_DEPTH)
            crop = np.array([GARG_CROP[0] * h, GARG_CROP[1] * h, GARG_CROP[2] * w, GARG_CROP[3] * w]).astype(np.int32)
            box = np.zeros(mask.shape)
            box[crop[0]:crop[1], crop[2]:crop[3]] = 1
            mask = mask & (box > 0)
            if not mask.any():
                continue
            g, p, u = gt[mask].astype(np.float64), pred[mask].astype(np.float64), unc[mask].astype(np.float64)
            if not args.no_median_scaling:
                p = p * (np.median(g) / np.median(p))
            p = np.clip(p, EVAL_MIN_DEPTH, EVAL_MAX_DEPTH)
            result = theirs["compute_aucs"](g, p, u)
            for m in scores:
                scores[m].append(result[m])
        for m, values in scores.items():
            ause, aurg = np.mean(values, axis=0)
            ours_ause, ours_aurg = metrics[f"test/ause_{m}/{source}"], metrics[f"test/aurg_{m}/{source}"]
            worst = max(worst, abs(ause - ours_ause), abs(aurg - ours_aurg))
            print(f"  {source:<10} {m:<8} AUSE theirs {ause:.6f} ours {ours_ause:.6f} | AURG theirs {aurg:.6f} ours {ours_aurg:.6f}")
    verdict = "equal" if worst <= args.tolerance else "DIFFERENT"
    print(f"largest difference {worst:.2e}: {verdict} within {args.tolerance:g}")
    sys.exit(0 if worst <= args.tolerance else 1)


if __name__ == "__main__":
    main()
