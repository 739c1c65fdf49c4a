"""AUSE/AURG against an independent restatement of Poggi et al.'s protocol (boolean masks, one
percentile per step, NumPy's trapezoids), known answers, and one process = two-process DDP."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from depthbins.metrics.sparsification import _QUANTS, UNCERTAINTY_METRICS, SparsificationMetric, image_sparsification, percentile_of_sorted


def restated(gt, pred, unc):
    """The protocol as written in the issue, step by step, with masks (no sorting tricks)."""
    err = {"abs_rel": np.abs(gt - pred) / gt, "rmse": (gt - pred) ** 2, "a1": np.maximum(gt / pred, pred / gt)}

    def value(m, keep):
        e = err[m][keep]
        return {"abs_rel": e.mean(), "rmse": np.sqrt(e.mean()), "a1": (e >= 1.25).mean()}[m]

    def sparsify(m, u):
        out = []
        for q in range(0, 100, 2):
            keep = -u >= np.percentile(-u, q)
            out.append(value(m, keep))
        return np.array(out + [0.0])

    x = np.linspace(0, 1, 51)
    area = lambda y: float(np.sum((y[1:] + y[:-1]) / 2 * np.diff(x)))  # noqa: E731
    result = {}
    for m in UNCERTAINTY_METRICS:
        s, o = sparsify(m, unc), sparsify(m, err[m])
        full = value(m, np.ones_like(gt, bool))
        result[m] = (area(s) - area(o), full - area(s))
    return result


def _image(rng, n, ties=False):
    gt = rng.uniform(2, 80, n)
    pred = gt * np.exp(rng.normal(0, 0.3, n))
    unc = rng.random(n)
    if ties:
        unc = np.round(unc * 7) / 7  # many equal values: the percentile lands on ties
    return gt, pred, unc


@pytest.mark.parametrize("seed, n, ties", [(0, 1000, False), (1, 2513, True), (2, 50, False), (3, 17, True), (4, 20000, False)])
def test_equal_to_the_restated_protocol(seed, n, ties):
    gt, pred, unc = _image(np.random.default_rng(seed), n, ties)
    ours = image_sparsification(gt, pred, unc)
    for m, (ause, aurg) in restated(gt, pred, unc).items():
        assert ours[m]["ause"] == pytest.approx(ause, abs=1e-6) and ours[m]["aurg"] == pytest.approx(aurg, abs=1e-6), m


@pytest.mark.parametrize("kind", ["normal", "ties", "adjacent floats", "float32 values", "one value"])
def test_the_thresholds_are_numpys_percentiles_bit_for_bit(kind):
    """The cuts read NumPy's linear percentile off the sorted values; bit-equal to np.percentile
    (a threshold one ulp off would move a pixel across a step) for every size from 1 to 600."""
    rng = np.random.default_rng(7)
    for n in range(1, 601):
        x = {"normal": lambda: rng.standard_normal(n),
             "ties": lambda: rng.integers(0, 4, n).astype(np.float64),
             "adjacent floats": lambda: 1.0 + np.finfo(np.float64).eps * rng.integers(0, 3, n),
             "float32 values": lambda: rng.random(n).astype(np.float32).astype(np.float64) * 1e-3,
             "one value": lambda: np.full(n, 0.3)}[kind]()
        assert np.array_equal(percentile_of_sorted(np.sort(x), _QUANTS), np.percentile(x, _QUANTS)), n


def test_known_answers():
    gt, pred, _ = _image(np.random.default_rng(5), 3000)
    err = {"abs_rel": np.abs(gt - pred) / gt, "rmse": (gt - pred) ** 2, "a1": np.maximum(gt / pred, pred / gt)}
    for m in UNCERTAINTY_METRICS:
        perfect = image_sparsification(gt, pred, err[m])[m]
        assert perfect["ause"] == pytest.approx(0, abs=1e-12)  # ranks the pixels as their error does
        assert perfect["aurg"] > 0
        constant = image_sparsification(gt, pred, np.full_like(gt, 0.3))[m]
        assert constant["aurg"] == pytest.approx(0.01 * constant["random"], rel=1e-9)  # only the closing 0 differs from random
        reversed_ = image_sparsification(gt, pred, -err[m])[m]
        assert reversed_["aurg"] < 0 and reversed_["ause"] > perfect["ause"]


def _batches(seed=0, images=6):
    rng = np.random.default_rng(seed)
    out = []
    for i in range(images):
        gt, pred, unc = _image(rng, int(rng.integers(200, 900)), ties=i % 2 == 1)
        out.append((torch.from_numpy(gt), torch.from_numpy(pred), {"entropy": torch.from_numpy(unc), "std": torch.from_numpy(unc**2 + 0.1 * rng.random(len(unc)))}, i))
    return out


def test_metric_is_the_mean_over_images_and_keeps_rows():
    images = _batches()
    metric = SparsificationMetric(["entropy", "std"], per_image=True)
    for gt, pred, unc, i in images:
        metric.update([gt], [pred], [unc], [i])
    result = metric.compute()
    for src in ("entropy", "std"):
        for m in UNCERTAINTY_METRICS:
            per = [image_sparsification(g.numpy(), p.numpy(), u[src].numpy())[m] for g, p, u, _ in images]
            assert float(result[f"ause_{m}/{src}"]) == pytest.approx(np.mean([r["ause"] for r in per]), rel=1e-12)
            assert float(result[f"aurg_{m}/{src}"]) == pytest.approx(np.mean([r["aurg"] for r in per]), rel=1e-12)
    index, scores = metric.per_image()
    assert index.tolist() == list(range(6)) and scores.shape == (6, 2, 3, 2)
    curves = metric.curves()
    assert curves["entropy"].shape == (3, 51) and curves["oracle"].shape == (3, 51) and curves["entropy"][:, -1].tolist() == [0, 0, 0]
    with pytest.raises(ValueError, match="at least one"):
        SparsificationMetric([])


def _ddp_worker(rank, world, port, queue):
    import torch.distributed as dist

    dist.init_process_group("gloo", init_method=f"tcp://127.0.0.1:{port}", rank=rank, world_size=world)
    metric = SparsificationMetric(["entropy", "std"], per_image=True)
    for gt, pred, unc, i in _batches()[rank::world]:
        metric.update([gt], [pred], [unc], [i])
    result = {k: float(v) for k, v in metric.compute().items()}
    index, scores = metric.per_image()  # collective calls: every rank makes them
    curve = metric.curves()["entropy"]
    if rank == 0:
        queue.put((result, index.tolist(), scores.numpy(), curve))
    dist.barrier()
    dist.destroy_process_group()


def test_two_process_ddp_equals_one_process():
    import socket

    import torch.multiprocessing as mp

    single = SparsificationMetric(["entropy", "std"], per_image=True)
    for gt, pred, unc, i in _batches():
        single.update([gt], [pred], [unc], [i])
    expected = {k: float(v) for k, v in single.compute().items()}
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    ctx = mp.get_context("spawn")
    queue = ctx.Queue()
    procs = [ctx.Process(target=_ddp_worker, args=(r, 2, port, queue)) for r in range(2)]
    for p in procs:
        p.start()
    result, index, scores, curve = queue.get(timeout=180)
    for p in procs:
        p.join(timeout=120)
        assert p.exitcode == 0
    assert result.keys() == expected.keys()
    for k, v in expected.items():
        assert result[k] == pytest.approx(v, rel=1e-12), k
    assert index == list(range(6)) and np.allclose(scores, single.per_image()[1].numpy(), rtol=1e-12)
    assert np.allclose(curve, single.curves()["entropy"], rtol=1e-12)
