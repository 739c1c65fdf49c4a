"""What the short-training study scripts share (``uniformizing_study.py``, ``monodepth2_train.py``):
the data root's image extension and the Eigen score of a trained network on the test split, so
that their one-line results compare."""

from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Callable
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
#: The shared Monodepth2 bench (``../shared/monodepth2-bench``), whose ``md2_compat`` loads a
#: Monodepth2 checkout (``$MONODEPTH2_DIR``) on current torch.
MD2_BENCH = Path(os.environ.get("MONODEPTH2_BENCH", ROOT.parent / "shared" / "monodepth2-bench" / "bench_monodepth2.py"))


def monodepth2_compat():
    """The shared bench's ``md2_compat`` module (the one place a study extends ``sys.path``: the
    bench lives outside this repository)."""
    import importlib

    if str(MD2_BENCH.parent) not in sys.path:
        sys.path.insert(0, str(MD2_BENCH.parent))
    return importlib.import_module("md2_compat")


def load_monodepth2():
    """Monodepth2's modules from ``$MONODEPTH2_DIR`` (the shared bench's ``md2_compat.load()``), its
    deprecation warnings on current torch silenced."""
    import warnings

    warnings.simplefilter("ignore")
    return monodepth2_compat().load()


def add_run_args(ap: argparse.ArgumentParser, steps: int) -> argparse.ArgumentParser:
    """The options both scripts take with the same meaning and defaults (data, size, batch, lr,
    budget, seed, threads, test images, output), so that their runs line up."""
    ap.add_argument("--data-root", default=str(ROOT / "data" / "synthetic_kitti"))
    ap.add_argument("--img-ext", default=None, help="jpg | png (default: what the data root's synth_config.txt says, else jpg)")
    ap.add_argument("--size", default="64x192")
    ap.add_argument("--batch", type=int, default=4)
    ap.add_argument("--lr", type=float, default=1e-4)
    ap.add_argument("--steps", type=int, default=steps)
    ap.add_argument("--every", type=int, default=10)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--test-images", type=int, default=40)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--out", default=None)
    return ap


def image_ext(root: Path, ext: str | None) -> str:
    """``ext``, else what the root's ``splits/synth_config.txt`` says (``ext: png``), else ``jpg``."""
    if ext is not None:
        return ext
    config = Path(root) / "splits" / "synth_config.txt"
    if not config.is_file():
        return "jpg"
    return next((line.split(":", 1)[1].strip() for line in config.read_text().splitlines() if line.startswith("ext:")), "jpg")


def score_test(dm, predict_disp: Callable, n_images: int, min_depth: float = 0.1, max_depth: float = 100.0,
               median_scaling: bool = True, scale_factor: float = 1.0) -> dict[str, float]:
    """Depthbins' Eigen metric (equal to Monodepth2's ``evaluate_depth.py`` to 1e-6) over the first
    ``n_images`` of ``dm.test_set``; ``predict_disp((1, 3, H, W) image in [0, 1]) -> (1, 1, H, W)``
    sigmoid-range disparity. Prints the one-line summary and returns the metrics."""
    import torch

    from depthbins.geometry.disparity import disp_to_depth
    from depthbins.metrics.eigen_metric import EigenDepthMetric

    metric = EigenDepthMetric(median_scaling=median_scaling, scale_factor=scale_factor)
    with torch.no_grad():
        for i in range(min(n_images, len(dm.test_set))):
            disp = predict_disp(dm.test_set[i]["image"][None].float() / 255)
            scaled, _ = disp_to_depth(disp, min_depth, max_depth)
            metric.update(scaled, [torch.as_tensor(dm.gt_depths[i])])
    result = {k: float(v) for k, v in metric.compute().items()}
    print(f"test AbsRel {result['abs_rel']:.3f} (constant-depth {result['const_abs_rel']:.3f}, ratio {result['abs_rel'] / result['const_abs_rel']:.2f}), "
          f"RMSE {result['rmse']:.2f}, d1 {result['a1']:.3f}")
    return result
