"""The fused volume head (logits conv → softmax → soft-argmax → occupancy, one backward, chunked)
equals the unfused operations."""

from __future__ import annotations

import functools

import pytest
import torch
import torch.nn.functional as F

from depthbins.discretization import AdaptiveBinsHead, SpacingIncreasingHead, UniformHead
from depthbins.discretization import volume as volume_module
from depthbins.discretization.base import soft_argmax
from depthbins.discretization.volume import volume_head
from depthbins.geometry import DEFAULT_DEPTH_RANGE
from depthbins.losses.uniformizing import bin_occupancy, uniformizing_loss


def _inputs(dtype, B=2, N=5, H=4, W=6, C=3, seed=0):
    g = torch.Generator().manual_seed(seed)
    x = torch.randn(B, C, H + 2, W + 2, generator=g, dtype=dtype)  # padded features
    w = torch.randn(N, C, 3, 3, generator=g, dtype=dtype) * 0.5
    b = torch.randn(N, generator=g, dtype=dtype) * 0.1
    bins = torch.rand(B, N, generator=g, dtype=dtype).sort(1).values
    weights = (torch.rand(B, 1, H, W, generator=g, dtype=dtype) > 0.3).to(dtype) * torch.rand(B, 1, H, W, generator=g, dtype=dtype)
    gd = torch.randn(B, 1, H, W, generator=g, dtype=dtype)
    return x, w, b, bins, weights, gd


def _fused(x, w, b, bins, weights, scope="image"):
    disp, volume = volume_head(x, w, b, bins)
    occ, _ = bin_occupancy(None, weights, scope, volume)
    return disp, occ


def _plain(x, w, b, bins, weights, scope="image"):
    prob = torch.softmax(F.conv2d(x, w, b), 1)
    occ, _ = bin_occupancy(prob, weights, scope)
    return soft_argmax(prob, bins), occ


@pytest.fixture(params=["one_chunk", "chunk_per_image", "held", "recomputed"])
def chunking(request, monkeypatch):
    if request.param != "one_chunk":
        monkeypatch.setattr(volume_module, "CHUNK_BYTES", 1)  # every image its own chunk
    if request.param in ("held", "recomputed"):
        monkeypatch.setattr(volume_module, "CACHE_BYTES", 0)  # not kept: the backward recomputes the volume
        # held: the forward's chunks serve the occupancy; recomputed: the occupancy recomputes P too
        monkeypatch.setattr(volume_module, "HOLD_FOR_OCCUPANCY", request.param == "held")
    return request.param


@pytest.mark.parametrize("scope", ["image", "batch"])
def test_gradcheck_float64(scope, chunking):
    x, w, b, bins, weights, _ = _inputs(torch.float64)
    args = tuple(t.clone().requires_grad_(True) for t in (x, w, b, bins))
    assert torch.autograd.gradcheck(lambda *a: _fused(*a, weights, scope), args)
    assert torch.autograd.gradcheck(lambda *a: _fused(*a, weights, scope)[0], args)  # only the disparity
    assert torch.autograd.gradcheck(lambda *a: _fused(*a, weights, scope)[1], args)  # only the occupancy


@pytest.mark.parametrize("dtype, tol", [(torch.float32, 2e-5), (torch.float64, 1e-11)])
def test_values_and_gradients_equal_the_unfused_ops(dtype, tol, chunking):
    x, w, b, bins, weights, gd = _inputs(dtype, B=3, N=32, H=8, W=12, C=8)
    gocc = torch.randn(3, 32, dtype=dtype)
    results = []
    for f in (_fused, _plain):
        args = tuple(t.clone().requires_grad_(True) for t in (x, w, b, bins))
        disp, occ = f(*args, weights)
        ((disp * gd).sum() + (occ * gocc).sum()).backward()
        results.append((disp.detach(), occ.detach(), *(a.grad for a in args)))
    for a, b in zip(*results):
        torch.testing.assert_close(a, b, atol=tol, rtol=tol)


@pytest.mark.parametrize("norm", ["abs", "squared", "l2"])
@pytest.mark.parametrize("variant", ["ii", "i"])
def test_uniformizing_loss_through_the_volume(norm, variant):
    x, w, b, bins, weights, _ = _inputs(torch.float64, N=8)
    x1, x2 = x.clone().requires_grad_(True), x.clone().requires_grad_(True)
    disp, volume = volume_head(x1, w, b, bins)
    fused = uniformizing_loss(None, weights, variant, norm=norm, volume=volume) + disp.mean()
    prob = torch.softmax(F.conv2d(x2, w, b), 1)
    plain = uniformizing_loss(prob, weights, variant, norm=norm) + soft_argmax(prob, bins).mean()
    fused.backward()
    plain.backward()
    torch.testing.assert_close(fused, plain)
    torch.testing.assert_close(x1.grad, x2.grad)
    torch.testing.assert_close(volume.prob(), prob.detach())


@pytest.mark.parametrize("make", [functools.partial(UniformHead, num_bins=8, temperature=0.5), functools.partial(SpacingIncreasingHead, num_bins=8, depth_range=DEFAULT_DEPTH_RANGE),
                                  functools.partial(AdaptiveBinsHead, num_bins=8, temperature=0.5)], ids=["ud", "sid", "addv"])
def test_heads_train_through_the_fused_volume_and_evaluate_without(make):
    torch.manual_seed(0)
    head = make(16)
    x = torch.randn(2, 16, 6, 10, requires_grad=True)
    out = head(x)
    assert out.volume is not None and out.prob is None
    with torch.no_grad():
        plain = head(x)
    assert plain.volume is None and plain.prob is not None
    torch.testing.assert_close(out.disp, plain.disp, atol=1e-6, rtol=0)
    torch.testing.assert_close(out.volume.prob(), plain.prob)
    ones = torch.ones(2, 1, 6, 10)
    (out.disp.mean() + uniformizing_loss(None, ones, volume=out.volume)).backward()
    grads = {n: p.grad.clone() for n, p in head.named_parameters()}
    x_grad = x.grad.clone()
    head.zero_grad()
    x.grad = None
    prob = head.prob(x)
    bins = out.bins if not isinstance(head, AdaptiveBinsHead) else head.bins(x)
    (soft_argmax(prob, bins).mean() + uniformizing_loss(prob, ones)).backward()
    for n, p in head.named_parameters():
        torch.testing.assert_close(grads[n], p.grad, atol=1e-6, rtol=1e-5)
    torch.testing.assert_close(x_grad, x.grad, atol=1e-6, rtol=1e-5)


def test_channels_last_features_equal_nchw():
    x, w, b, bins, weights, gd = _inputs(torch.float64, B=2, N=7, H=5, W=6)
    gocc = torch.randn(2, 7, dtype=torch.float64)
    out = []
    for cl in (False, True):
        xi = (x.contiguous(memory_format=torch.channels_last) if cl else x.clone()).requires_grad_(True)
        disp, volume = volume_head(xi, w, b, bins)
        occ, _ = bin_occupancy(None, weights, "image", volume)
        ((disp * gd).sum() + (occ * gocc).sum()).backward()
        assert volume.prob().is_contiguous(memory_format=torch.channels_last) == cl
        out.append((disp.detach(), occ.detach(), xi.grad))
    for a, b_ in zip(*out):
        torch.testing.assert_close(a, b_)
    xi = x.contiguous(memory_format=torch.channels_last).requires_grad_(True)
    args = (xi, w.clone().requires_grad_(True), b.clone().requires_grad_(True), bins.clone().requires_grad_(True))
    assert torch.autograd.gradcheck(lambda t, ww, bb, bn: _fused(t, ww, bb, bn, weights), args)  # the weight's gradient by its own product


@pytest.mark.parametrize("size", [(5, 6), (5, 7), (8, 8)], ids=["two_pixel_blocks", "odd_pixels", "eight_pixel_blocks"])
@pytest.mark.parametrize("layout", ["nchw", "channels_last"])
def test_the_contractions_equal_einsum_in_either_layout(layout, size):
    g = torch.Generator().manual_seed(3)
    prob = torch.rand(3, 7, *size, generator=g, dtype=torch.float64)
    if layout == "channels_last":
        prob = prob.contiguous(memory_format=torch.channels_last)
    per_bin = torch.rand(3, 7, generator=g, dtype=torch.float64)
    per_pixel = torch.rand(3, 2, *size, generator=g, dtype=torch.float64)[:, 1:]  # a strided view, as a chunk's slice is
    assert volume_module.pixel_blocks(3, size[0] * size[1]) == {(5, 6): 2, (5, 7): 1, (8, 8): 8}[size]
    torch.testing.assert_close(volume_module.contract_bins(prob, per_bin), torch.einsum("bnhw,bn->bhw", prob, per_bin).unsqueeze(1))
    torch.testing.assert_close(volume_module.contract_pixels(prob, per_pixel), torch.einsum("bnhw,bhw->bn", prob, per_pixel[:, 0]))


@pytest.mark.parametrize("size", [(5, 9), (4, 6)], ids=["odd_pixels", "pixel_blocks"])
@pytest.mark.parametrize("cols_bytes", [1, 2**30], ids=["image_by_image", "one_product"])
def test_the_weight_gradient_by_one_product_equals_the_convolution_backward(cols_bytes, size, monkeypatch):
    """The logits convolution's weight and bias gradients from im2col of channels-last features
    equal aten's convolution backward (on a slice of a batch too, as the chunks are), with the
    product over whole rows or over pixel blocks."""
    monkeypatch.setattr(volume_module, "COLS_BYTES", cols_bytes)
    g = torch.Generator().manual_seed(3)
    h, w = size
    for dtype, tol in ((torch.float32, 1e-5), (torch.float64, 1e-12)):
        x = torch.randn(4, 6, h + 2, w + 2, generator=g, dtype=dtype).contiguous(memory_format=torch.channels_last)
        grad = torch.randn(4, 9, h, w, generator=g, dtype=dtype).contiguous(memory_format=torch.channels_last)
        weight = torch.randn(9, 6, 3, 3, generator=g, dtype=dtype)
        _, ref_w, ref_b = torch.ops.aten.convolution_backward(grad[1:].contiguous(), x[1:].contiguous(), weight, [9], [1, 1], [0, 0], [1, 1],
                                                              False, [0, 0], 1, [False, True, True])
        got_w, got_b = volume_module.conv3x3_weight_grad(grad[1:], x[1:])
        torch.testing.assert_close(got_w, ref_w, atol=tol, rtol=tol)
        torch.testing.assert_close(got_b, ref_b, atol=tol, rtol=tol)
        only_w, no_b = volume_module.conv3x3_weight_grad(grad[1:], x[1:], bias=False)  # no pass for a bias that is not wanted
        assert no_b is None
        torch.testing.assert_close(only_w, ref_w, atol=tol, rtol=tol)


@pytest.mark.parametrize("route_from", [2, 10**6], ids=["product", "nchw_copies"])
@pytest.mark.parametrize("mask", [(True, True, True), (False, True, False), (True, False, True), (True, False, False)], ids=str)
def test_each_backward_route_gives_what_is_asked_and_equals_aten(route_from, mask, monkeypatch):
    """Both CPU routes of conv3x3_backward (the product from N bins on, NCHW copies below) return the
    gradients the mask asks for, equal to aten's on the same channels-last tensors; the fused head's
    float64 gradcheck holds through either."""
    monkeypatch.setattr(volume_module, "PRODUCT_MIN_BINS", route_from)
    g = torch.Generator().manual_seed(5)
    x = torch.randn(3, 4, 6, 8, generator=g, dtype=torch.float64).contiguous(memory_format=torch.channels_last)
    grad = torch.randn(3, 7, 4, 6, generator=g, dtype=torch.float64).contiguous(memory_format=torch.channels_last)
    weight = torch.randn(7, 4, 3, 3, generator=g, dtype=torch.float64)
    got = volume_module.conv3x3_backward(grad, x, weight, list(mask))
    ref = torch.ops.aten.convolution_backward(grad, x, weight, [7], [1, 1], [0, 0], [1, 1], False, [0, 0], 1, list(mask))
    for asked, a, b in zip(mask, got, ref):
        assert (a is not None) == asked
        if asked:
            torch.testing.assert_close(a, b, atol=1e-12, rtol=1e-12)
    if mask == (True, True, True):
        x_, w_, b_, bins, weights, _ = _inputs(torch.float64, N=7, C=4)
        args = (x_.contiguous(memory_format=torch.channels_last).requires_grad_(True), w_.requires_grad_(True), b_.requires_grad_(True), bins.requires_grad_(True))
        assert torch.autograd.gradcheck(lambda t, ww, bb, bn: _fused(t, ww, bb, bn, weights), args)


def test_no_volume_is_stored_for_the_backward():
    """What autograd keeps for the fused head: the features, the (small) conv weights, bins and the
    disparity — never a (B, N, H, W) tensor."""
    x, w, b, bins, weights, _ = _inputs(torch.float32, B=2, N=64, H=16, W=24, C=4)
    sizes = []
    with torch.autograd.graph.saved_tensors_hooks(lambda t: sizes.append(tuple(t.shape)) or t, lambda t: t):
        disp, volume = volume_head(x.requires_grad_(True), w, b, bins)
        occ, _ = bin_occupancy(None, weights, "image", volume)
    assert (2, 64, 16, 24) not in sizes and max(torch.Size(s).numel() for s in sizes) == x.numel()


@pytest.mark.parametrize("cache_bytes, hold, kept", [(0, False, False), (0, True, False), (2 * 64 * 16 * 24 * 4, True, True)],
                         ids=["recomputed", "held_for_the_occupancy", "kept"])
def test_only_a_small_volume_is_kept_until_its_backward(cache_bytes, hold, kept, monkeypatch):
    """The head keeps its probabilities from the forward through the occupancy to the backward only
    up to ``CACHE_BYTES``; a larger one is held until the occupancy has read it
    (``HOLD_FOR_OCCUPANCY``), or recomputed for the occupancy too — the same occupancy and the same
    gradients every way, and the backward drops what was kept."""
    monkeypatch.setattr(volume_module, "CACHE_BYTES", cache_bytes)
    monkeypatch.setattr(volume_module, "HOLD_FOR_OCCUPANCY", hold)
    x, w, b, bins, weights, gd = _inputs(torch.float32, B=2, N=64, H=16, W=24, C=4)
    xg = x.clone().requires_grad_(True)
    disp, volume = volume_head(xg, w, b, bins)
    assert (volume.cache is not None) == (kept or hold) and volume.held == (hold and not kept)
    if kept or hold:
        assert sum(t.numel() for t in volume.cache) == 2 * 64 * 16 * 24
    assert (volume.totals is None) == (kept or hold)  # the sparse occupancy's totals only when nothing is held
    occ, _ = bin_occupancy(None, weights, "image", volume)
    expected, _ = bin_occupancy(torch.softmax(F.conv2d(x, w, b), 1), weights, "image")
    torch.testing.assert_close(occ, expected)
    assert (volume.cache is not None) == kept  # still there for the backward if kept; a held one is gone
    gocc = torch.randn_like(occ)
    ((disp * gd).sum() + (occ * gocc).sum()).backward()
    assert volume.cache is None  # dropped by the backward
    xr = x.clone().requires_grad_(True)
    plain_disp, plain_occ = _plain(xr, w, b, bins, weights)
    ((plain_disp * gd).sum() + (plain_occ * gocc).sum()).backward()
    torch.testing.assert_close(xg.grad, xr.grad, atol=2e-5, rtol=2e-5)


def test_the_volume_is_freed_without_the_cyclic_collector_after_the_backward():
    """The fused head's output, its autograd node and the Volume reference each other; the backward
    cuts the cycle so that the volume (and the features it holds) goes with the step's last
    reference, not at the next run of Python's cyclic GC (a training loop grew ~65 MB a step)."""
    import gc
    import weakref

    x, w, b, bins, weights, _ = _inputs(torch.float32, B=2, N=8, H=6, W=8, C=3)
    enabled = gc.isenabled()
    gc.collect()
    gc.disable()
    try:
        disp, volume = volume_head(x.requires_grad_(True), w, b, bins)
        occ, _ = bin_occupancy(None, weights, "image", volume)
        (disp.sum() + occ.sum()).backward()
        alive = weakref.ref(volume)
        del disp, volume, occ
        assert alive() is None
    finally:
        if enabled:
            gc.enable()


@pytest.mark.parametrize("kind", ["mostly_kept", "mostly_dropped", "all_kept", "all_dropped", "fractions"])
def test_a_recomputed_volume_reads_its_occupancy_from_the_fewer_pixels(kind, monkeypatch):
    """A volume that is not kept takes its occupancy from P at the pixels an auto-mask keeps, or
    from the forward's totals minus the dropped pixels, whichever are fewer: the same occupancy
    and gradients as the unfused ops for every mix of weights (zeros, ones, fractions), in both
    layouts; float64 gradcheck through the complement."""
    monkeypatch.setattr(volume_module, "CACHE_BYTES", 0)
    monkeypatch.setattr(volume_module, "HOLD_FOR_OCCUPANCY", False)
    x, w, b, bins, _, gd = _inputs(torch.float64, B=3, N=9, H=6, W=7, C=4, seed=11)
    g = torch.Generator().manual_seed(12)
    u = torch.rand(3, 1, 6, 7, generator=g, dtype=torch.float64)
    weights = {"mostly_kept": (u > 0.15).double(), "mostly_dropped": (u > 0.85).double(), "all_kept": torch.ones_like(u),
               "all_dropped": torch.zeros_like(u), "fractions": torch.where(u > 0.5, 1.0, u * 2).where(u > 0.1, 0.0)}[kind]
    gocc = torch.randn(3, 9, generator=g, dtype=torch.float64)
    for cl in (False, True):
        xs = x.contiguous(memory_format=torch.channels_last) if cl else x
        results = []
        for f in (_fused, _plain):
            args = tuple(t.clone().requires_grad_(True) for t in (xs, w, b, bins))
            disp, occ = f(*args, weights)
            ((disp * gd).sum() + (occ * gocc).sum()).backward()
            results.append((occ.detach(), *(a.grad for a in args)))
        for got, expected in zip(*results):
            torch.testing.assert_close(got, expected, atol=1e-12, rtol=1e-12)
    if kind == "mostly_kept":
        args = tuple(t.clone().requires_grad_(True) for t in (x, w, b, bins))
        assert torch.autograd.gradcheck(lambda *a: _fused(*a, weights)[1], args)


def test_the_occupancy_of_a_recomputed_volume_recomputes_only_the_fewer_pixels(monkeypatch):
    """With 90 % of the pixels kept, the occupancy computes P at the 10 % dropped ones."""
    monkeypatch.setattr(volume_module, "CACHE_BYTES", 0)
    monkeypatch.setattr(volume_module, "HOLD_FOR_OCCUPANCY", False)
    x, w, b, bins, _, _ = _inputs(torch.float32, B=1, N=6, H=10, W=10, C=3)
    weights = torch.ones(1, 1, 10, 10)
    weights[0, 0, :1] = 0  # 10 of 100 pixels dropped
    _, volume = volume_head(x.clone().requires_grad_(True), w, b, bins)
    seen = []
    real = volume.pixel_probs
    monkeypatch.setattr(volume, "pixel_probs", lambda i, pixels: seen.append(int(pixels.sum())) or real(i, pixels))
    occ, _ = bin_occupancy(None, weights, "image", volume)
    assert seen == [10]
    torch.testing.assert_close(occ, bin_occupancy(torch.softmax(F.conv2d(x, w, b), 1), weights, "image")[0])


def test_a_held_volume_serves_the_occupancy_without_a_convolution_and_is_dropped_by_it(monkeypatch):
    """A volume over ``CACHE_BYTES`` held for the occupancy: the occupancy runs no logits
    convolution of its own and drops the held chunks; without an occupancy read the backward uses
    them and recomputes nothing. Gradients equal the unfused ops either way."""
    monkeypatch.setattr(volume_module, "CACHE_BYTES", 0)
    monkeypatch.setattr(volume_module, "HOLD_FOR_OCCUPANCY", True)
    monkeypatch.setattr(volume_module, "CHUNK_BYTES", 1)
    x, w, b, bins, weights, gd = _inputs(torch.float32, B=3, N=7, H=5, W=6, C=3, seed=4)
    calls = []
    real = volume_module.Volume.chunk_logits
    monkeypatch.setattr(volume_module.Volume, "chunk_logits", lambda self, sl: calls.append(sl) or real(self, sl))
    for read_occupancy in (True, False):
        calls.clear()
        xg = x.clone().requires_grad_(True)
        disp, volume = volume_head(xg, w, b, bins)
        assert len(calls) == 3 and volume.held  # the forward: one convolution per image
        loss = (disp * gd).sum()
        if read_occupancy:
            occ, _ = bin_occupancy(None, weights, "image", volume)
            assert len(calls) == 3 and volume.cache is None and not volume.held
            loss = loss + occ.square().sum()
        loss.backward()
        assert len(calls) == (6 if read_occupancy else 3)  # the backward recomputes only what the occupancy dropped
        xr = x.clone().requires_grad_(True)
        plain_disp, plain_occ = _plain(xr, w, b, bins, weights)
        ((plain_disp * gd).sum() + (plain_occ.square().sum() if read_occupancy else 0)).backward()
        torch.testing.assert_close(xg.grad, xr.grad, atol=2e-5, rtol=2e-5)


def test_loss_compile_compiles_the_heads_volume_arithmetic_and_only_then():
    from depthbins.discretization.base import ProbabilityEstimator
    from depthbins.stack import build_model

    for flag in (False, True):
        model = build_model(["discretization=addv", "bins=4", "data.height=64", "data.width=192", f"loss.compile={str(flag).lower()}"])
        estimators = [m for m in model.depth_net.modules() if isinstance(m, ProbabilityEstimator)]
        assert len(estimators) == 4 and all(m.compiled is flag for m in estimators)


@pytest.mark.slow
@pytest.mark.parametrize("cache_bytes", [2**30, 0], ids=["kept", "recomputed"])
def test_the_compiled_volume_arithmetic_equals_the_eager_one(cache_bytes, monkeypatch):
    """``compiled=True`` (``loss.compile``): the softmax + soft-argmax of each chunk and the
    backward's bracket times P and bins' gradient (with the softmax, for a recomputed volume) run
    through torch.compile; values and every gradient equal eager."""
    monkeypatch.setattr(volume_module, "CACHE_BYTES", cache_bytes)
    used = []
    real = volume_module.compiled_form
    monkeypatch.setattr(volume_module, "compiled_form", lambda fn: used.append(fn.__name__) or real(fn))
    x, w, b, bins, weights, gd = _inputs(torch.float32, B=2, N=6, H=5, W=7)
    x = x.contiguous(memory_format=torch.channels_last)
    gocc = torch.randn(2, 6)
    out = {}
    for compiled in (False, True):
        leaves = [t.clone().requires_grad_(True) for t in (x, w, b, bins)]
        disp, volume = volume_head(*leaves, compiled=compiled)
        assert volume.compiled is compiled
        occ, _ = bin_occupancy(None, weights, "image", volume)
        ((disp * gd).sum() + (occ * gocc).sum()).backward()
        out[compiled] = [disp.detach(), occ.detach(), *(t.grad for t in leaves)]
    for eager, comp in zip(out[False], out[True]):
        torch.testing.assert_close(comp, eager, rtol=1e-5, atol=1e-6)
    assert set(used) == {"fused_forward_chunk", "fused_logits_grad" if cache_bytes else "fused_recomputed_grad"}
