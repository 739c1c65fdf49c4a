"""Monodepth2's pose evaluation (``evaluate_pose.py``): the absolute trajectory error of 5-frame
snippets with per-snippet scale alignment, on KITTI odometry sequences 09 and 10.

For every start frame ``i``, the 4 predicted frame-to-frame transforms ``T(i → i+1) … T(i+3 → i+4)``
and the ground truth's (from ``poses/<nn>.txt``) are chained from the snippet's first frame
(:func:`dump_xyz`); the predicted positions are moved so the first ones coincide, scaled by the
least-squares factor ``Σ gt·pred / Σ pred²``, and the error is ``‖scaled pred − gt‖_F / 5``
(:func:`compute_ate`). The result is the mean and standard deviation over snippets. Monocular
poses are only known up to scale, hence the alignment.
"""

from __future__ import annotations

import numpy as np

TRACK_LENGTH = 5


def dump_xyz(source_to_target: np.ndarray) -> np.ndarray:
    """Camera positions ``(n + 1, 3)`` of a chain of ``n`` 4×4 transforms, starting at the origin."""
    xyzs = []
    cam_to_world = np.eye(4)
    xyzs.append(cam_to_world[:3, 3])
    for T in source_to_target:
        cam_to_world = np.dot(cam_to_world, T)
        xyzs.append(cam_to_world[:3, 3])
    return np.array(xyzs)


def compute_ate(gt_xyz: np.ndarray, pred_xyz: np.ndarray) -> float:
    """Monodepth2's ``compute_ate``: align the first positions, fit the scale, RMSE / length."""
    offset = gt_xyz[0] - pred_xyz[0]
    pred = pred_xyz + offset[None, :]
    scale = np.sum(gt_xyz * pred) / np.sum(pred**2)
    alignment_error = pred * scale - gt_xyz
    return float(np.sqrt(np.sum(alignment_error**2)) / gt_xyz.shape[0])


def global_to_local(gt_global: np.ndarray) -> np.ndarray:
    """Ground-truth camera-to-world poses ``(M, 4, 4)`` → frame-to-frame transforms ``(M − 1, 4, 4)``
    in the predictions' convention (points of frame i → frame i + 1)."""
    return np.stack([np.linalg.inv(np.linalg.inv(gt_global[i - 1]) @ gt_global[i]) for i in range(1, len(gt_global))])


def snippet_ates(pred_local: np.ndarray, gt_global: np.ndarray, track_length: int = TRACK_LENGTH) -> np.ndarray:
    """ATE of every snippet: ``pred_local (M − 1, 4, 4)`` frame-to-frame predictions (frame i → i + 1,
    the pose net's ``T`` for the pair (i, i + 1)) against ``gt_global (M, 4, 4)``."""
    gt_local = global_to_local(gt_global)
    if len(pred_local) != len(gt_local):
        raise ValueError(f"{len(pred_local)} predicted transforms for {len(gt_global)} ground-truth poses (expected {len(gt_global) - 1})")
    ates = []
    for i in range(0, len(gt_global) - 1):
        ates.append(compute_ate(dump_xyz(gt_local[i : i + track_length - 1]), dump_xyz(pred_local[i : i + track_length - 1])))
    return np.array(ates)
