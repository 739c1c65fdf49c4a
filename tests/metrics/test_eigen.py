"""The Eigen protocol against an independent per-image NumPy implementation (Monodepth2's)."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
import torch

from depthbins.metrics import EigenDepthMetric, compute_errors, eigen_crop_mask, evaluate_image
from depthbins.metrics.depth_errors import batch_post_process_disparity


def numpy_eval(pred_disp, gt_depth, median=True):
    """Monodepth2's evaluate_depth.py per image, in NumPy and OpenCV."""
    h, w = gt_depth.shape
    disp = cv2.resize(pred_disp, (w, h))
    depth = 1 / disp
    mask = np.logical_and(gt_depth > 1e-3, gt_depth < 80)
    crop = np.array([0.40810811 * h, 0.99189189 * h, 0.03594771 * w, 0.96405229 * w]).astype(np.int32)
    cm = np.zeros(mask.shape)
    cm[crop[0] : crop[1], crop[2] : crop[3]] = 1
    mask = np.logical_and(mask, cm)
    depth, gt = depth[mask], gt_depth[mask]
    ratio = np.median(gt) / np.median(depth) if median else 1.0
    depth = np.clip(depth * ratio, 1e-3, 80)
    thresh = np.maximum(gt / depth, depth / gt)
    return np.array([
        np.mean(np.abs(gt - depth) / gt), np.mean((gt - depth) ** 2 / gt), np.sqrt(np.mean((gt - depth) ** 2)),
        np.sqrt(np.mean((np.log(gt) - np.log(depth)) ** 2)), (thresh < 1.25).mean(), (thresh < 1.25**2).mean(), (thresh < 1.25**3).mean(),
    ]), ratio


def _sample(rng, h=75, w=248, ph=32, pw=96):
    gt = rng.uniform(2, 90, (h, w))
    gt[rng.random((h, w)) < 0.7] = 0  # sparse, with values past the 80 m cap
    disp = rng.uniform(0.01, 0.5, (ph, pw)).astype(np.float32)
    return disp, gt.astype(np.float32)


def test_metric_equals_numpy_per_image_mean():
    rng = np.random.default_rng(0)
    samples = [_sample(rng, h, w) for h, w in [(75, 248), (74, 244), (75, 248), (76, 250)]]
    metric = EigenDepthMetric()
    for disp, gt in samples:
        metric.update(torch.from_numpy(disp)[None, None], [torch.from_numpy(gt)])
    out = metric.compute()
    ref = [numpy_eval(d, g) for d, g in samples]
    expected = np.mean([r[0] for r in ref], 0)
    for i, name in enumerate(["abs_rel", "sq_rel", "rmse", "rmse_log", "a1", "a2", "a3"]):
        assert out[name].item() == pytest.approx(expected[i], rel=2e-4), name
    ratios = np.array([r[1] for r in ref])
    assert out["ratio_mean"].item() == pytest.approx(ratios.mean(), rel=1e-5)
    assert out["ratio_std"].item() == pytest.approx(ratios.std(), rel=1e-3)
    assert out["count"].item() == 4


def test_crop_fractions_are_truncated_like_monodepth2():
    m = eigen_crop_mask(375, 1242)
    rows, cols = np.nonzero(m.numpy())
    assert (rows.min(), rows.max() + 1, cols.min(), cols.max() + 1) == (153, 371, 44, 1197)


def test_cap_and_median_scaling():
    gt = torch.full((20, 30), 10.0)
    disp = torch.full((20, 30), 0.5)  # depth 2 m, median scaled to 10 m: perfect
    errors, ratio = evaluate_image(disp, gt)
    assert ratio.item() == pytest.approx(5.0) and errors[0].item() == pytest.approx(0.0, abs=1e-7)
    errors, _ = evaluate_image(disp, gt, median_scaling=False, scale_factor=5.4)
    assert errors[0].item() == pytest.approx(abs(10 - 10.8) / 10, rel=1e-6)
    far = torch.full((20, 30), 1e-4)  # 10 km predicted, capped at 80 m
    errors, _ = evaluate_image(far, gt, median_scaling=False)
    assert errors[0].item() == pytest.approx(7.0, rel=1e-6)
    assert evaluate_image(disp, torch.zeros(20, 30)) is None


def test_compute_errors_known_values():
    gt = torch.tensor([1.0, 2.0, 4.0])
    pred = torch.tensor([1.0, 2.5, 3.0])
    e = compute_errors(gt, pred).numpy()
    assert e[0] == pytest.approx((0 + 0.25 + 0.25) / 3)
    assert e[4] == pytest.approx(1 / 3) and e[5] == pytest.approx(1.0)  # 1.25 is not < 1.25


def test_post_processing_matches_monodepth2_definition():
    l = torch.rand(2, 8, 40)
    r = torch.rand(2, 8, 40)
    out = batch_post_process_disparity(l, r)
    # left border takes the flipped prediction, right border the original, the middle the mean
    torch.testing.assert_close(out[..., 0], r[..., 0])
    torch.testing.assert_close(out[..., -1], l[..., -1])
    torch.testing.assert_close(out[..., 20], 0.5 * (l[..., 20] + r[..., 20]))


def _ddp_worker(rank, world, port, samples, queue):
    import torch.distributed as dist

    dist.init_process_group("gloo", init_method=f"tcp://127.0.0.1:{port}", rank=rank, world_size=world)
    metric = EigenDepthMetric()
    for disp, gt in samples[rank::world]:
        metric.update(torch.from_numpy(disp)[None, None], [torch.from_numpy(gt)])
    out = metric.compute()
    if rank == 0:
        queue.put({k: v.item() for k, v in out.items()})
    dist.destroy_process_group()


@pytest.mark.slow
def test_ddp_reduction_equals_single_process():
    import socket

    import torch.multiprocessing as mp

    rng = np.random.default_rng(1)
    samples = [_sample(rng) for _ in range(5)]
    single = EigenDepthMetric()
    for disp, gt in samples:
        single.update(torch.from_numpy(disp)[None, None], [torch.from_numpy(gt)])
    expected = {k: v.item() for k, v in single.compute().items()}
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    ctx = mp.get_context("spawn")
    queue = ctx.Queue()
    mp.start_processes(_ddp_worker, args=(2, port, samples, queue), nprocs=2, start_method="spawn")
    got = queue.get(timeout=60)
    for k, v in expected.items():
        assert got[k] == pytest.approx(v, rel=1e-9), k


@pytest.mark.parametrize("crop", ["garg", "none"])
@pytest.mark.parametrize("shape", [(375, 1242), (370, 1224), (9, 31)])
def test_valid_indices_are_boolean_indexing_in_the_same_order(crop, shape):
    from depthbins.metrics.depth_errors import valid_indices, valid_mask

    rng = np.random.default_rng(1)
    gt = torch.from_numpy(rng.uniform(-1, 90, shape).astype(np.float32))
    gt[torch.from_numpy(rng.random(shape) < 0.5)] = 0
    values = torch.from_numpy(rng.random(shape).astype(np.float32))
    index = valid_indices(gt, crop)
    mask = valid_mask(gt, crop)
    assert index.numel() == int(mask.sum()) > 0
    assert torch.equal(values.flatten()[index], values[mask])
    assert torch.equal(gt.flatten()[index], gt[mask])
