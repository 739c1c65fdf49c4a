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
