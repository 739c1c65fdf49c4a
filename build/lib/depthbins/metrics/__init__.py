"""Eigen evaluation protocol: a functional per-image core and a DDP-safe torchmetrics Metric."""

from depthbins.metrics.depth_errors import METRIC_NAMES, compute_errors, eigen_crop_mask, evaluate_image
from depthbins.metrics.eigen_metric import EigenDepthMetric

__all__ = ["METRIC_NAMES", "EigenDepthMetric", "compute_errors", "eigen_crop_mask", "evaluate_image"]
