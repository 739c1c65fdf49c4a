"""Losses of the paper, one module each, and their per-scale combination (Eq. 10)."""

from depthbins.losses.objective import LossOutput, SelfSupervisedObjective
from depthbins.losses.photometric import min_reprojection, photometric_error
from depthbins.losses.smoothness import edge_aware_smoothness, mean_normalise
from depthbins.losses.ssim import SSIM, ssim_loss
from depthbins.losses.uniformizing import bin_occupancy, uniformizing_loss

__all__ = ["LossOutput", "SSIM", "SelfSupervisedObjective", "bin_occupancy", "edge_aware_smoothness", "mean_normalise", "min_reprojection",
           "photometric_error", "ssim_loss", "uniformizing_loss"]
