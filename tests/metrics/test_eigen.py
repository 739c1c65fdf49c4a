"""The Eigen protocol against an independent per-image NumPy implementation (Monodepth2's)."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
import torch

from depthbins.metrics import EigenDepthMetric, compute_errors, eigen_crop_mask, evaluate_image
from depthbins.metrics.depth_errors import batch_post_process_disparity


def monodepth2_evaluate(pred_disps, gt_depths, split="eigen", stereo=False):
    """Monodepth2's evaluate_depth.py (its loop after the network), restated line by line in NumPy
    float32 and OpenCV: the oracle the protocol must equal to 1e-6."""
    MIN_DEPTH, MAX_DEPTH, STEREO_SCALE_FACTOR = 1e-3, 80, 5.4
    disable_median_scaling, pred_depth_scale_factor = (True, STEREO_SCALE_FACTOR) if stereo else (False, 1)

    def compute_errors(gt, pred):
        thresh = np.maximum((gt / pred), (pred / gt))
        a1 = (thresh < 1.25).mean()
        a2 = (thresh < 1.25**2).mean()
        a3 = (thresh < 1.25**3).mean()
        rmse = np.sqrt(((gt - pred) ** 2).mean())
        rmse_log = np.sqrt(((np.log(gt) - np.log(pred)) ** 2).mean())
        abs_rel = np.mean(np.abs(gt - pred) / gt)
        sq_rel = np.mean(((gt - pred) ** 2) / gt)
        return abs_rel, sq_rel, rmse, rmse_log, a1, a2, a3

    errors, ratios = [], []
    for i in range(len(pred_disps)):
        gt_depth = gt_depths[i]
        gt_height, gt_width = gt_depth.shape[:2]
        pred_disp = cv2.resize(pred_disps[i], (gt_width, gt_height))
        pred_depth = 1 / pred_disp
        if split == "eigen":
            mask = np.logical_and(gt_depth > MIN_DEPTH, gt_depth < MAX_DEPTH)
            crop = np.array([0.40810811 * gt_height, 0.99189189 * gt_height, 0.03594771 * gt_width, 0.96405229 * gt_width]).astype(np.int32)
            crop_mask = np.zeros(mask.shape)
            crop_mask[crop[0] : crop[1], crop[2] : crop[3]] = 1
            mask = np.logical_and(mask, crop_mask)
        else:
            mask = gt_depth > 0
        pred_depth = pred_depth[mask]
        gt_depth = gt_depth[mask]
        pred_depth *= pred_depth_scale_factor
        if not disable_median_scaling:
            ratio = np.median(gt_depth) / np.median(pred_depth)
            ratios.append(ratio)
            pred_depth *= ratio
        pred_depth[pred_depth < MIN_DEPTH] = MIN_DEPTH
        pred_depth[pred_depth > MAX_DEPTH] = MAX_DEPTH
        errors.append(compute_errors(gt_depth, pred_depth))
    return np.array(errors).mean(0), np.array(ratios)


def numpy_eval(pred_disp, gt_depth, median=True):
    """One image through :func:`monodepth2_evaluate`: ``(errors (7,), ratio)``."""
    errors, ratios = monodepth2_evaluate([pred_disp], [gt_depth], stereo=not median)
    return errors, (ratios[0] if median else 1.0)


def _sample(rng, h=75, w=248, ph=32, pw=96):
    gt = rng.uniform(2, 90, (h, w))
    gt[rng.random((h, w)) < 0.7] = 0  # sparse, with values past the 80 m cap
    disp = rng.uniform(0.01, 0.5, (ph, pw)).astype(np.float32)
    return disp, gt.astype(np.float32)


@pytest.mark.parametrize("split, stereo", [("eigen", False), ("eigen", True), ("eigen_benchmark", False), ("eigen_benchmark", True)])
def test_protocol_equals_monodepth2s_evaluate_to_1e_6(split, stereo):
    """Full-size ground truth (KITTI's sizes, sparse, values past 80 m) and per-pixel random
    disparities at 416x128: the case where a float32 F.interpolate was 3.6e-4 off on SqRel."""
    rng = np.random.default_rng(0)
    shapes = [(375, 1242), (370, 1224), (374, 1238), (376, 1241)] if split == "eigen" else [(352, 1216)] * 4
    gts, disps = [], []
    for h, w in shapes:
        gt = rng.uniform(2, 90, (h, w)).astype(np.float32)
        gt[rng.random((h, w)) < (0.8 if split == "eigen" else 0.3)] = 0
        gts.append(gt)
        disps.append(rng.uniform(0.01, 0.5, (128, 416)).astype(np.float32))
    expected, ratios = monodepth2_evaluate(disps, gts, split, stereo)
    metric = EigenDepthMetric(median_scaling=not stereo, scale_factor=5.4 if stereo else 1.0, crop="garg" if split == "eigen" else "none")
    for d, g in zip(disps, gts):
        metric.update(torch.from_numpy(d)[None, None], [torch.from_numpy(g)])
    out = metric.compute()
    for i, name in enumerate(["abs_rel", "sq_rel", "rmse", "rmse_log", "a1", "a2", "a3"]):
        assert out[name].item() == pytest.approx(float(expected[i]), rel=1e-6, abs=1e-12), name
    if not stereo:
        assert out["ratio_mean"].item() == pytest.approx(float(ratios.mean()), rel=1e-6)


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
        assert out[name].item() == pytest.approx(expected[i], rel=1e-6), name
    ratios = np.array([r[1] for r in ref])
    assert out["ratio_mean"].item() == pytest.approx(ratios.mean(), rel=1e-6)
    assert out["ratio_std"].item() == pytest.approx(ratios.std(), rel=1e-4)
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


def test_without_median_scaling_the_ratio_is_a_diagnostic_and_the_median_scaled_metrics_come_beside():
    rng = np.random.default_rng(3)
    samples = [_sample(rng, h, w) for h, w in [(75, 248), (74, 244), (76, 250)]]
    unscaled = EigenDepthMetric(median_scaling=False, also_median=True)
    scaled = EigenDepthMetric(median_scaling=True)
    for disp, gt in samples:
        for m in (unscaled, scaled):
            m.update(torch.from_numpy(disp)[None, None], [torch.from_numpy(gt)])
    a, b = unscaled.compute(), scaled.compute()
    ratios = np.array([numpy_eval(d, g)[1] for d, g in samples])
    assert a["ratio_mean"].item() == pytest.approx(ratios.mean(), rel=1e-6)  # reported, not applied
    assert a["ratio_mean"].item() != pytest.approx(1.0)
    for name in ("abs_rel", "rmse", "a1"):
        assert a[f"median_scaled/{name}"].item() == pytest.approx(b[name].item(), rel=1e-9)
    assert a["abs_rel"].item() != pytest.approx(b["abs_rel"].item(), rel=1e-3)
    assert "median_scaled/abs_rel" not in b  # with median scaling there is one row
