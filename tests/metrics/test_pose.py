"""Monodepth2's pose evaluation: known answers."""

from __future__ import annotations

import numpy as np
import pytest

from depthbins.metrics.pose import compute_ate, dump_xyz, global_to_local, snippet_ates


def _trajectory(n=12, seed=0):
    """Camera-to-world poses of a car-like drive: forward ~1 m per frame, slow yaw."""
    rng = np.random.default_rng(seed)
    poses, T = [], np.eye(4)
    for _ in range(n):
        poses.append(T.copy())
        yaw = rng.normal(0, 0.03)
        step = np.eye(4)
        step[:3, :3] = [[np.cos(yaw), 0, np.sin(yaw)], [0, 1, 0], [-np.sin(yaw), 0, np.cos(yaw)]]
        step[:3, 3] = [rng.normal(0, 0.05), rng.normal(0, 0.01), 1.0 + rng.normal(0, 0.1)]
        T = T @ step
    return np.stack(poses)


def test_ground_truth_through_the_evaluator_gives_zero():
    gt = _trajectory()
    ates = snippet_ates(global_to_local(gt), gt)
    assert ates.shape == (len(gt) - 1,) and np.abs(ates).max() < 1e-12


def test_a_scaled_trajectory_is_aligned_away():
    gt = _trajectory()
    pred = global_to_local(gt).copy()
    pred[:, :3, 3] *= 0.27  # monocular scale
    assert np.abs(snippet_ates(pred, gt)).max() < 1e-12


def test_known_noise_gives_the_expected_error():
    """One snippet by hand: positions along z, prediction off by +d in x at the last frame only."""
    gt_xyz = np.array([[0, 0, 0], [0, 0, 1], [0, 0, 2], [0, 0, 3], [0, 0, 4]], dtype=float)
    d = 0.2
    pred_xyz = gt_xyz.copy()
    pred_xyz[-1, 0] += d
    # least-squares scale s = Σ gt·pred / Σ pred² = 30 / (30 + d²); residuals (s − 1)·z and s·d
    s = 30 / (30 + d**2)
    assert compute_ate(gt_xyz, pred_xyz) == pytest.approx(np.sqrt((s - 1) ** 2 * 30 + (s * d) ** 2) / 5, rel=1e-12)
    # and through the transforms: the last step gets the x offset
    steps = []
    for i in range(4):
        T = np.eye(4)
        T[2, 3] = 1.0
        if i == 3:
            T[0, 3] = d
        steps.append(T)
    np.testing.assert_allclose(dump_xyz(np.stack(steps)), pred_xyz)


def test_monodepth2s_loop_over_snippets_and_lengths_must_match():
    gt = _trajectory(8)
    pred = global_to_local(gt)
    rng = np.random.default_rng(1)
    noisy = pred.copy()
    noisy[:, :3, 3] += rng.normal(0, 0.05, (len(pred), 3))
    ates = snippet_ates(noisy, gt)
    # the same as Monodepth2's loop written out: every start frame, slices that shorten at the end
    expected = [compute_ate(dump_xyz(pred[i : i + 4]), dump_xyz(noisy[i : i + 4])) for i in range(len(gt) - 1)]
    np.testing.assert_allclose(ates, expected)
    assert ates.mean() > 0
    with pytest.raises(ValueError, match="expected 7"):
        snippet_ates(noisy[:-1], gt)
