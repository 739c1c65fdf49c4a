"""Small helpers the notebooks share: finding artifacts, loading frames, per-image errors."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import torch
from omegaconf import OmegaConf
from torch.utils.data import default_collate

from depthbins.metrics.depth_errors import METRIC_NAMES, evaluate_image


def _log_dir() -> Path:
    root = Path(os.environ.get("PROJECT_ROOT", Path(__file__).resolve().parents[2]))
    return root / "logs" / "train"


def default_checkpoint() -> Path:
    """``last.ckpt`` of the newest run under ``logs/train/runs``."""
    runs = sorted((_log_dir() / "runs").glob("*/checkpoints/last.ckpt"), key=lambda p: p.stat().st_mtime)
    if not runs:
        raise FileNotFoundError("no checkpoint under logs/train/runs: run `make train` first or set DEPTHBINS_CKPT")
    return runs[-1]


def default_sweep() -> Path | None:
    sweeps = sorted((_log_dir() / "multiruns").glob("*"), key=lambda p: p.stat().st_mtime)
    return sweeps[-1] if sweeps else None


def _datamodule(cfg, stage: str):
    from depthbins.stack import eval_datamodule

    dm = eval_datamodule(OmegaConf.create(cfg), max_workers=0)
    dm.setup(stage)
    return dm


def load_frames(cfg: dict, n: int = 2) -> dict:
    """``n`` evenly spaced validation samples (with ground truth when the split has it), collated."""
    ds = _datamodule(cfg, "validate").val_set
    idx = np.linspace(0, len(ds) - 1, min(n, len(ds))).astype(int)
    return default_collate([ds[int(i)] for i in idx])


@torch.no_grad()
def per_image_errors(module, cfg: dict) -> dict[str, np.ndarray]:
    """Per-image Eigen errors and median ratios of a model on its test split."""
    dm = _datamodule(cfg, "test")
    rows, ratios = [], []
    for item, gt in zip(dm.test_set, dm.gt_depths):
        disp = module.predict_disp(item["image"][None].float() / 255)
        scaled, _ = module.depth_net.to_depth(disp)
        out = evaluate_image(scaled[0, 0], torch.from_numpy(np.asarray(gt, dtype=np.float32)))
        if out is not None:
            rows.append(out[0].numpy())
            ratios.append(out[1].item())
    rows = np.array(rows)
    return {**{k: rows[:, i] for i, k in enumerate(METRIC_NAMES)}, "ratio": np.array(ratios)}


@torch.no_grad()
def uncertainty_study(module, cfg: dict, sources, deciles: int = 10) -> dict:
    """The test split scored as ``depthbins-eval`` scores it, for the uncertainty notebook:
    ``{"metrics": AUSE/AURG, "curves": mean curves, "example": one image's RGB, GT-pixel AbsRel
    and uncertainty maps, "calibration": {source: mean AbsRel per uncertainty decile}, "coverage":
    {"cover<level>/<source>": share, "nll/<source>": nats} for the sources with a distribution over
    depth (:mod:`depthbins.metrics.calibration`), "calibrated": their names}``."""
    import cv2

    from depthbins.metrics.depth_errors import scaled_depths, valid_indices
    from depthbins.metrics.sparsification import SparsificationMetric

    from depthbins.uncertainty.sources import calibrated
    from depthbins.metrics.eigen_metric import EigenDepthMetric

    sources = tuple(sources)
    dm = _datamodule(cfg, "test")
    metric = SparsificationMetric(sources)
    in_metres = calibrated(sources)
    coverage = EigenDepthMetric(module.test_metric.median_scaling, module.test_metric.scale_factor, calibration_sources=in_metres) if in_metres else None
    pooled: dict[str, list[np.ndarray]] = {s: [] for s in sources}
    errors: list[np.ndarray] = []
    example = None
    median_scaling, scale_factor = module.test_metric.median_scaling, module.test_metric.scale_factor
    for item, gt in zip(dm.test_set, dm.gt_depths):
        image = item["image"][None].float() / 255
        scaled, maps, dists = module.predict_with_uncertainty(image, sources)
        gt = torch.from_numpy(np.asarray(gt, dtype=np.float32))
        if coverage is not None:
            coverage.update(scaled, [gt], [0], None, dists)
        index = valid_indices(gt)
        result = scaled_depths(scaled[0, 0], gt, median_scaling, scale_factor, index=index)
        if result is None:
            continue
        g, p, _ = (t.numpy() for t in result)
        full = {s: cv2.resize(maps[s][0, 0].numpy(), (gt.shape[1], gt.shape[0])) for s in sources}
        u = {s: full[s].reshape(-1)[index.numpy()] for s in sources}
        metric.update([g], [p], [u])
        err = np.abs(g - p) / g
        errors.append(err)
        for s in sources:
            pooled[s].append(u[s])
        if example is None:
            rows, cols = np.unravel_index(index.numpy(), gt.shape)
            example = {"rgb": item["image"].permute(1, 2, 0).numpy(), "shape": tuple(gt.shape), "rows": rows, "cols": cols, "abs_rel": err,
                       "maps": full}
    err = np.concatenate(errors)
    calibration = {}
    for s in sources:
        u = np.concatenate(pooled[s])
        edges = np.quantile(u, np.linspace(0, 1, deciles + 1))
        which = np.clip(np.searchsorted(edges, u, side="right") - 1, 0, deciles - 1)
        calibration[s] = np.array([err[which == k].mean() if (which == k).any() else np.nan for k in range(deciles)])
    cover = {k: float(v) for k, v in coverage.compute().items() if k.startswith(("cover", "nll/"))} if coverage is not None else {}
    return {"metrics": {k: float(v) for k, v in metric.compute().items()}, "curves": metric.curves(), "example": example, "calibration": calibration,
            "images": int(metric.count), "coverage": cover, "calibrated": in_metres}
