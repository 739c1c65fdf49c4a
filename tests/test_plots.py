"""Figures: Fig. 5b puts the median-scaled prediction on the ground truth's axis."""

from __future__ import annotations

import numpy as np

from depthbins.plots import colormap, disparity_histograms, figure_to_array, plot_disparity_histograms


def _scene(scale: float, seed: int = 0):
    rng = np.random.default_rng(seed)
    depth = np.tile(np.linspace(4, 60, 48)[:, None], (1, 64)) * rng.uniform(0.9, 1.1, (48, 64))
    gt = np.where(rng.random((48, 64)) < 0.3, depth, 0.0)  # sparse, like a Velodyne map
    pred_disp = scale / depth  # the network's disparity: right shape, arbitrary monocular scale
    return pred_disp[None], gt[None]


def test_the_prediction_is_median_scaled_onto_the_ground_truths_axis():
    pred, gt = _scene(scale=50.0)  # ~50x the metric disparity, as on the synthetic main job
    h = disparity_histograms(pred, gt)
    assert abs(h.ratios[0] - 50.0) / 50 < 0.05  # median(gt depth) / median(predicted depth)
    assert h.pred_share_inside(0) > 0.98  # the predicted histogram has its mass inside the axis
    assert abs(h.pred[0].sum() - h.gt[0].sum()) <= 0.02 * h.gt[0].sum()
    # the old plot's fixed 0-0.6 axis, unscaled: not one predicted pixel inside
    assert ((pred[0][gt[0] > 0] >= 0) & (pred[0][gt[0] > 0] <= 0.6)).mean() == 0
    fig = plot_disparity_histograms(h)
    img = figure_to_array(fig)
    assert img.ndim == 3 and img.shape[2] == 3 and img.dtype == np.uint8


def test_colormap_shape_and_range():
    rgb = colormap(np.random.default_rng(0).random((5, 7)))
    assert rgb.shape == (5, 7, 3) and rgb.dtype == np.uint8
