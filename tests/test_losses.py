"""Losses: SSIM, photometric error, min-reprojection + auto-masking, smoothness, uniformizing, objective."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from depthbins.discretization import HeadOutput
from depthbins.geometry import DEFAULT_DEPTH_RANGE, DEFAULT_NORMALISED_K, scale_intrinsics, transformation_from_parameters
from depthbins.losses import (
    SSIM,
    SelfSupervisedObjective,
    bin_occupancy,
    edge_aware_smoothness,
    mean_normalise,
    min_reprojection,
    photometric_error,
    ssim_loss,
    uniformizing_loss,
)
from depthbins.losses.uniformizing import mask_to_weights
from tests import monodepth2_ref as ref

H, W = 64, 192


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_ssim_loss_identical_images_is_zero(dtype):
    x = torch.rand(2, 3, 16, 20, dtype=dtype)
    assert ssim_loss(x, x).abs().max().item() == pytest.approx(0.0, abs=1e-6)


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_ssim_matches_monodepth2(dtype):
    x, y = torch.rand(2, 3, 32, 40, dtype=dtype), torch.rand(2, 3, 32, 40, dtype=dtype)
    # float32: Monodepth2's own round-off on random images is ~2e-6 (see the next test)
    torch.testing.assert_close(ssim_loss(x, y), ref.SSIM()(x, y), atol=5e-6 if dtype == torch.float32 else 1e-12, rtol=0)


def test_ssim_round_off_is_monodepth2s_own():
    """On smooth images SSIM's variance terms cancel; the float32 difference to Monodepth2 must stay
    within Monodepth2's own float32 error against float64."""
    base = torch.rand(2, 3, 32, 40).cumsum(-1) / 40 * 0.2 + 0.4
    x, y = base, base + 0.01 * torch.rand_like(base)
    exact = ref.SSIM()(x.double(), y.double())
    own_error = (ref.SSIM()(x, y).double() - exact).abs().max()
    ours_error = (ssim_loss(x, y).double() - exact).abs().max()
    assert ours_error <= 2 * own_error + 1e-7
    torch.testing.assert_close(SSIM()(x, y), ssim_loss(x, y))
    assert ssim_loss(x, y).min() >= 0 and ssim_loss(x, y).max() <= 1
    torch.testing.assert_close(ssim_loss(x, y), ssim_loss(y, x))


def test_ssim_rejects_mismatched_shapes():
    with pytest.raises(ValueError, match="one shape"):
        ssim_loss(torch.rand(1, 3, 8, 8), torch.rand(1, 3, 8, 9))


def test_photometric_error_matches_monodepth2():
    tgt = torch.rand(2, 3, 16, 24)
    pred = torch.rand(2, 2, 3, 16, 24)
    pe = photometric_error(pred, tgt)
    assert pe.shape == (2, 2, 16, 24)
    for s in range(2):
        torch.testing.assert_close(pe[:, s : s + 1], ref.compute_reprojection_loss(ref.SSIM(), pred[:, s], tgt), atol=1e-6, rtol=0)
    # alpha = 0 is the plain L1 error
    torch.testing.assert_close(photometric_error(pred, tgt, 0.0), (pred - tgt[:, None]).abs().mean(2))


def test_min_reprojection_picks_identity_on_static_scene():
    """Static camera and scene: the unwarped sources already match, so auto-masking picks the identity."""
    tgt = torch.rand(2, 3, 16, 24)
    sources = tgt[:, None].repeat(1, 2, 1, 1, 1)
    identity = photometric_error(sources, tgt)
    wrong_warp = photometric_error(torch.rand(2, 2, 3, 16, 24), tgt)
    loss_map, valid = min_reprojection(wrong_warp, identity)
    assert not valid.any()
    assert loss_map.abs().max() < 1e-4  # identity error (0) + tiny noise
    # a perfect warp against moving sources wins everywhere
    moving = photometric_error(torch.rand(2, 2, 3, 16, 24), tgt)
    loss_map, valid = min_reprojection(identity * 0 + 1e-3 * torch.rand_like(identity), moving)
    assert valid.all()


def test_min_reprojection_masked_pixels_keep_identity_loss():
    rep = torch.tensor([[[[0.5]], [[0.6]]]])  # (1, 2, 1, 1)
    ident = torch.tensor([[[[0.2]], [[0.9]]]])
    loss_map, valid = min_reprojection(rep, ident, noise=0.0)
    assert loss_map.item() == pytest.approx(0.2) and not valid.item()
    loss_map, valid = min_reprojection(rep, None)
    assert loss_map.item() == pytest.approx(0.5) and valid.item()
    loss_map, _ = min_reprojection(rep, None, average=True)
    assert loss_map.item() == pytest.approx(0.55)


def test_smoothness_matches_monodepth2_and_is_zero_for_constant_disparity():
    disp, img = torch.rand(2, 1, 16, 24), torch.rand(2, 3, 16, 24)
    norm = mean_normalise(disp)
    r_norm = disp / (disp.mean(2, True).mean(3, True) + 1e-7)
    torch.testing.assert_close(norm, r_norm)
    torch.testing.assert_close(edge_aware_smoothness(norm, img), ref.get_smooth_loss(r_norm, img))
    assert edge_aware_smoothness(torch.full((1, 1, 8, 8), 0.3), torch.rand(1, 3, 8, 8)).item() == 0.0
    torch.testing.assert_close(mean_normalise(disp).mean(dim=(2, 3)), torch.ones(2, 1), atol=1e-5, rtol=0)


# ---------------------------------------------------------------- uniformizing


def _volume(B=2, N=8, h=4, w=6, dtype=torch.float32):
    return torch.softmax(torch.randn(B, N, h, w, dtype=dtype) * 2, 1)


def test_uniformizing_zero_for_uniform_mean_and_positive_otherwise():
    N = 8
    # each pixel one-hot, pixels cycle through all bins evenly -> mean distribution uniform
    idx = torch.arange(2 * 4 * 4).view(2, 4, 4) % N
    onehot = torch.nn.functional.one_hot(idx, N).permute(0, 3, 1, 2).float()
    assert uniformizing_loss(onehot).item() == pytest.approx(0.0, abs=1e-7)
    assert uniformizing_loss(torch.full((1, N, 3, 3), 1 / N)).item() == pytest.approx(0.0, abs=1e-7)
    # everything in bin 0: |1 - 1/N| + (N-1)/N = 2(N-1)/N
    peaked = torch.zeros(1, N, 3, 3)
    peaked[:, 0] = 1
    assert uniformizing_loss(peaked).item() == pytest.approx(2 * (N - 1) / N)
    assert uniformizing_loss(peaked, norm="squared").item() == pytest.approx((1 - 1 / N) ** 2 + (N - 1) / N**2)
    assert uniformizing_loss(peaked, norm="l2").item() == pytest.approx(((1 - 1 / N) ** 2 + (N - 1) / N**2) ** 0.5)
    assert uniformizing_loss(_volume()).item() > 0


def test_uniformizing_counts_only_valid_pixels():
    N = 4
    prob = torch.zeros(1, N, 2, 2)
    prob[0, :, 0, 0] = torch.tensor([1.0, 0, 0, 0])
    prob[0, :, 0, 1] = torch.tensor([0, 1.0, 0, 0])
    prob[0, :, 1, 0] = torch.tensor([0, 0, 1.0, 0])
    prob[0, :, 1, 1] = torch.tensor([1.0, 0, 0, 0])  # bin 0 again: not uniform over all 4 pixels
    assert uniformizing_loss(prob).item() > 0
    valid = torch.tensor([[[True, True], [True, False]]])
    # 3 valid pixels over bins 0, 1, 2 -> occupancy (1/3,1/3,1/3,0): |1/3-1/4|*3 + 1/4 = 0.5
    assert uniformizing_loss(prob, valid).item() == pytest.approx(0.5)
    # a mask at twice the resolution is pooled to fractions (nearest-upsampled masked mean)
    fine = valid.repeat_interleave(2, 1).repeat_interleave(2, 2)
    assert uniformizing_loss(prob, fine).item() == pytest.approx(0.5)
    # an image with no valid pixel is left out of the mean, and alone it gives 0
    none = torch.zeros(1, 2, 2, dtype=torch.bool)
    assert uniformizing_loss(prob, none).item() == 0.0


def test_mask_to_weights_fraction():
    mask = torch.zeros(1, 4, 4, dtype=torch.bool)
    mask[0, :2, :1] = True  # two of the four fine pixels of the top-left coarse pixel
    w = mask_to_weights(mask, (2, 2))
    torch.testing.assert_close(w, torch.tensor([[[[0.5, 0.0], [0.0, 0.0]]]]))
    with pytest.raises(ValueError, match="integer multiple"):
        mask_to_weights(torch.ones(1, 5, 6, dtype=torch.bool), (2, 2))


def test_uniformizing_scope_batch_vs_image():
    N = 2
    a = torch.zeros(1, N, 1, 1)
    a[0, 0] = 1
    b = torch.zeros(1, N, 1, 1)
    b[0, 1] = 1
    prob = torch.cat([a, b])
    assert uniformizing_loss(prob, scope="batch").item() == pytest.approx(0.0)
    assert uniformizing_loss(prob, scope="image").item() == pytest.approx(1.0)


def test_uniformizing_argmax_variant_has_no_gradient():
    logits = torch.randn(2, 8, 4, 4, requires_grad=True)
    loss = uniformizing_loss(torch.softmax(logits, 1), variant="i")
    assert loss.item() > 0 and not loss.requires_grad
    loss = uniformizing_loss(torch.softmax(logits, 1), variant="ii")
    loss.backward()
    assert logits.grad.abs().sum() > 0


def test_uniformizing_rejects_unknown_options():
    with pytest.raises(ValueError, match="variant"):
        uniformizing_loss(_volume(), variant="iii")
    with pytest.raises(ValueError, match="norm"):
        uniformizing_loss(_volume(), norm="l1")


def test_bin_occupancy_sums_to_one():
    occ, count = bin_occupancy(_volume())
    torch.testing.assert_close(occ.sum(1), torch.ones(2))
    assert count.tolist() == [24.0, 24.0]


def test_smooth_abs_rounds_the_norm_off_within_delta_and_is_abs_outside():
    """``norm="smooth_abs"``: ``x²/(2δ) + δ/2`` for ``|x| < δ`` (δ = 1/N by default), ``|x|`` from δ on."""
    N = 8
    uniform = torch.full((1, N, 3, 3), 1 / N)
    assert uniformizing_loss(uniform, norm="smooth_abs").item() == pytest.approx(N * (1 / N) / 2)  # δ/2 per bin
    assert uniformizing_loss(uniform, norm="smooth_abs", delta=0.01).item() == pytest.approx(N * 0.005)
    peaked = torch.zeros(1, N, 3, 3)
    peaked[:, 0] = 1  # deviations 1 − 1/N and −1/N: none under δ = 1/N, so |·| exactly
    assert uniformizing_loss(peaked, norm="smooth_abs").item() == pytest.approx(uniformizing_loss(peaked).item())
    half = torch.zeros(1, N, 1, 2)  # bins 0 and 1 at 1/N ± 1/(2N), the rest at 1/N: two deviations inside δ = 1/N
    half[:, 0], half[:, 1], half[:, 2:] = 1 / N + 0.5 / N, 1 / N - 0.5 / N, 1 / N
    x = 0.5 / N
    assert uniformizing_loss(half, norm="smooth_abs").item() == pytest.approx(2 * (x * x * N / 2 + 0.5 / N) + (N - 2) * 0.5 / N)


@pytest.mark.parametrize("norm", ["abs", "squared", "l2", "smooth_abs"])
def test_gradcheck_uniformizing(norm):
    logits = torch.randn(2, 5, 3, 4, dtype=torch.float64, requires_grad=True)
    weights = torch.rand(2, 1, 3, 4, dtype=torch.float64)
    assert torch.autograd.gradcheck(lambda z: uniformizing_loss(torch.softmax(z, 1), weights, norm=norm), (logits,))


def test_gradcheck_photometric_and_smoothness():
    pred = torch.rand(1, 2, 3, 6, 7, dtype=torch.float64, requires_grad=True)
    tgt = torch.rand(1, 3, 6, 7, dtype=torch.float64)
    assert torch.autograd.gradcheck(lambda p: photometric_error(p, tgt), (pred,))
    disp = (torch.rand(1, 1, 6, 7, dtype=torch.float64) + 0.1).requires_grad_()
    assert torch.autograd.gradcheck(lambda d: edge_aware_smoothness(mean_normalise(d), tgt), (disp,))


# ---------------------------------------------------------------- objective vs Monodepth2


def _scene(B=2, height=H, width=W):
    Ks, inv_Ks = scale_intrinsics(DEFAULT_NORMALISED_K, width, height, 4)
    Ks = [torch.from_numpy(k)[None].repeat(B, 1, 1) for k in Ks]
    inv_Ks = [torch.from_numpy(k)[None].repeat(B, 1, 1) for k in inv_Ks]
    colors = {}
    for f in (0, -1, 1):
        base = torch.rand(B, 3, height, width)
        colors[(f, 0)] = base
        for s in range(1, 4):
            colors[(f, s)] = torch.nn.functional.interpolate(base, scale_factor=1 / 2**s, mode="area")
    disps = {s: torch.rand(B, 1, height // 2**s, width // 2**s) for s in range(4)}
    Ts = {f: transformation_from_parameters(torch.randn(B, 3) * 0.01, torch.randn(B, 3) * 0.1, invert=f < 0) for f in (-1, 1)}
    return colors, disps, Ks, inv_Ks, Ts


def test_objective_matches_monodepth2_compute_losses():
    colors, disps, Ks, inv_Ks, Ts = _scene()
    torch.manual_seed(123)
    r_total, r_scale, r_sel = ref.monodepth2_losses(disps, colors, {0: Ks[0]}, {0: inv_Ks[0]}, Ts, [0, -1, 1], H, W)
    objective = SelfSupervisedObjective(uniformizing_weight=0.0, keep_maps=True).bind_depth_range(DEFAULT_DEPTH_RANGE)
    torch.manual_seed(123)  # same noise draws: one randn per scale, in scale order
    out = objective(
        {s: HeadOutput(disp=d) for s, d in disps.items()},
        [colors[(0, s)] for s in range(4)],
        [torch.stack([colors[(-1, 0)], colors[(1, 0)]], 1)],
        torch.stack([Ts[-1], Ts[1]], 1),
        Ks,
    )
    torch.testing.assert_close(out.loss, r_total, atol=1e-6, rtol=1e-5)
    for s in range(4):
        torch.testing.assert_close(out.terms[f"loss/{s}"], r_scale[s].detach(), atol=1e-6, rtol=1e-5)
        agree = (out.maps[f"automask/{s}"] == r_sel[s]).float().mean()
        assert agree > 0.999  # warps agree to ~1e-6; a tie may flip a pixel


@pytest.mark.parametrize("avg_reprojection, automask", [(True, True), (False, False), (True, False)])
def test_objective_matches_monodepth2_with_its_reprojection_options(avg_reprojection, automask):
    """``loss.avg_reprojection`` and ``loss.automask=false`` are Monodepth2's ``--avg_reprojection``
    and ``--disable_automasking``: the same losses per scale."""
    colors, disps, Ks, inv_Ks, Ts = _scene()
    torch.manual_seed(123)
    r_total, r_scale, _ = ref.monodepth2_losses(disps, colors, {0: Ks[0]}, {0: inv_Ks[0]}, Ts, [0, -1, 1], H, W,
                                                avg_reprojection=avg_reprojection, automask=automask)
    objective = SelfSupervisedObjective(uniformizing_weight=0.0, avg_reprojection=avg_reprojection, automask=automask).bind_depth_range(DEFAULT_DEPTH_RANGE)
    torch.manual_seed(123)
    out = objective({s: HeadOutput(disp=d) for s, d in disps.items()}, [colors[(0, s)] for s in range(4)],
                    [torch.stack([colors[(-1, 0)], colors[(1, 0)]], 1)], torch.stack([Ts[-1], Ts[1]], 1), Ks)
    torch.testing.assert_close(out.loss, r_total, atol=1e-6, rtol=1e-5)
    for s in range(4):
        torch.testing.assert_close(out.terms[f"loss/{s}"], r_scale[s].detach(), atol=1e-6, rtol=1e-5)


@pytest.mark.slow
def test_the_compiled_objective_matches_monodepth2_and_the_eager_gradients():
    """``accel.compile=true`` (the photometric error through torch.compile): the same objective as
    Monodepth2's compute_losses to 1e-6 and the same disparity gradients as eager to round-off."""
    colors, disps, Ks, inv_Ks, Ts = _scene()
    torch.manual_seed(123)
    r_total, _, _ = ref.monodepth2_losses(disps, colors, {0: Ks[0]}, {0: inv_Ks[0]}, Ts, [0, -1, 1], H, W)
    grads = {}
    for compiled in (False, True):
        leaves = {s: d.clone().requires_grad_() for s, d in disps.items()}
        torch.manual_seed(123)
        out = SelfSupervisedObjective(uniformizing_weight=0.0, compile=compiled).bind_depth_range(DEFAULT_DEPTH_RANGE)(
            {s: HeadOutput(disp=d) for s, d in leaves.items()}, [colors[(0, s)] for s in range(4)],
            [torch.stack([colors[(-1, 0)], colors[(1, 0)]], 1)], torch.stack([Ts[-1], Ts[1]], 1), Ks)
        torch.testing.assert_close(out.loss, r_total, atol=1e-6, rtol=1e-5)
        out.loss.backward()
        grads[compiled] = [leaves[s].grad for s in range(4)]
    for eager, comp in zip(grads[False], grads[True]):
        torch.testing.assert_close(comp, eager, atol=1e-9, rtol=1e-4)


def test_a_failing_compiler_falls_back_to_the_eager_photometric_error(monkeypatch, caplog):
    import depthbins.losses.photometric as photometric

    def broken(*args):
        raise RuntimeError("InvalidCxxCompiler: no working C++ compiler found")

    from depthbins.compiling import CompiledOrEager

    kernel = CompiledOrEager(photometric._photometric_kernel)
    kernel.compiled = broken
    monkeypatch.setattr(photometric, "compiled_form", lambda fn: kernel)
    pred, tgt = torch.rand(1, 2, 3, 8, 10), torch.rand(1, 3, 8, 10)
    with caplog.at_level("WARNING", logger="depthbins"):
        out = photometric_error(pred, tgt, compiled=True)
        again = photometric_error(pred, tgt, compiled=True)
    torch.testing.assert_close(out, photometric_error(pred, tgt))
    torch.testing.assert_close(again, out)
    assert caplog.text.count("accel.compile: torch.compile of _photometric_kernel failed (RuntimeError: InvalidCxxCompiler") == 1


def test_a_compiled_function_stays_compiled_for_more_shapes_than_torch_s_default_limit():
    """One graph per input shape (static shapes): past dynamo's default limit of 8 a new shape would
    run eagerly without a word; the objective's compiled functions take a graph per scale and bin
    count, so CompiledOrEager raises the limit (module docstring)."""
    import torch._dynamo
    from torch._dynamo.utils import counters

    from depthbins.compiling import RECOMPILE_LIMIT, CompiledOrEager

    def scaled(x):
        return x * 2 + 1

    torch._dynamo.reset()
    counters.clear()
    form = CompiledOrEager(scaled, backend="eager")
    assert torch._dynamo.config.recompile_limit >= RECOMPILE_LIMIT > 12
    for n in range(1, 13):
        x = torch.randn(n)
        torch.testing.assert_close(form(x), scaled(x))
    assert counters["frames"]["ok"] == 12  # each shape compiled, none left to the eager fallback
    assert not counters["unimplemented"] and form.compiled is not None


def test_objective_uniformizing_term_and_gradients():
    colors, _, Ks, _, Ts = _scene()
    N = 8
    logits = {s: torch.randn(2, N, H // 2**s, W // 2**s, requires_grad=True) for s in range(4)}
    bins = torch.linspace(0, 1, N).expand(2, N)

    def outputs():
        res = {}
        for s, z in logits.items():
            p = torch.softmax(z, 1)
            res[s] = HeadOutput(disp=torch.einsum("bnhw,bn->bhw", p, bins)[:, None], prob=p, bins=bins)
        return res

    args = ([colors[(0, s)] for s in range(4)], [torch.stack([colors[(-1, 0)], colors[(1, 0)]], 1)], torch.stack([Ts[-1], Ts[1]], 1), Ks)
    with_u = SelfSupervisedObjective(uniformizing_weight=1.0).bind_depth_range(DEFAULT_DEPTH_RANGE)(outputs(), *args, monitors=True)
    torch.manual_seed(0)
    without = SelfSupervisedObjective(uniformizing_weight=0.0).bind_depth_range(DEFAULT_DEPTH_RANGE)(outputs(), *args)
    for s in range(4):
        assert with_u.terms[f"uniformizing/{s}"] > 0
        assert f"uniformizing_argmax/{s}" in with_u.terms
    expected_gap = sum(with_u.terms[f"uniformizing/{s}"] for s in range(4)) / 4
    # the noise differs between the two calls only at 1e-5 level
    assert (with_u.loss - without.loss).item() == pytest.approx(expected_gap.item(), abs=1e-4)
    with_u.loss.backward()
    assert all(z.grad.abs().sum() > 0 for z in logits.values())


def test_objective_rejects_bad_options():
    with pytest.raises(ValueError, match="uniformizing_variant"):
        SelfSupervisedObjective(uniformizing_variant="x")
    with pytest.raises(ValueError, match="ssim_weight"):
        SelfSupervisedObjective(ssim_weight=1.5)


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_box_mean_equals_avg_pool(dtype):
    from depthbins.losses.ssim import box_mean_3x3

    x = torch.rand(2, 4, 9, 11, dtype=dtype)
    torch.testing.assert_close(box_mean_3x3(x), torch.nn.functional.avg_pool2d(x, 3, 1), atol=3e-7 if dtype == torch.float32 else 1e-15, rtol=0)


@pytest.mark.parametrize("frames", [(0, -1, 1, "s"), (0, "s")], ids=["mono_stereo", "stereo"])
@pytest.mark.parametrize("side, flip", [("l", False), ("r", True)])
def test_stereo_objective_matches_monodepth2_compute_losses(frames, side, flip):
    """S and MS: the other camera's frame "s", warped with Monodepth2's fixed stereo_T, in the
    minimum reprojection and the auto-mask like any source (Monodepth2's compute_losses)."""
    from depthbins.data.kitti.raw_dataset import stereo_transform

    colors, disps, Ks, inv_Ks, Ts = _scene()
    B = disps[0].shape[0]
    colors[("s", 0)] = torch.rand(B, 3, H, W)
    stereo_T = torch.from_numpy(stereo_transform(side, flip))[None].repeat(B, 1, 1)
    Ts["s"] = stereo_T
    torch.manual_seed(7)
    r_total, r_scale, r_sel = ref.monodepth2_losses(disps, colors, {0: Ks[0]}, {0: inv_Ks[0]}, Ts, list(frames), H, W)
    objective = SelfSupervisedObjective(uniformizing_weight=0.0, keep_maps=True).bind_depth_range(DEFAULT_DEPTH_RANGE)
    torch.manual_seed(7)
    sources = list(frames[1:])
    out = objective(
        {s: HeadOutput(disp=d) for s, d in disps.items()},
        [colors[(0, s)] for s in range(4)],
        [torch.stack([colors[(f, 0)] for f in sources], 1)],
        torch.stack([Ts[f] for f in sources], 1),
        Ks,
    )
    torch.testing.assert_close(out.loss, r_total, atol=1e-6, rtol=1e-6)
    for s in range(4):
        torch.testing.assert_close(out.terms[f"loss/{s}"], r_scale[s].detach(), atol=1e-6, rtol=1e-6)
        assert (out.maps[f"automask/{s}"] == r_sel[s]).float().mean() > 0.999


def test_stereo_transform_is_monodepth2s():
    from depthbins.data.kitti.raw_dataset import stereo_transform

    for side, flip, tx in (("l", False, -0.1), ("l", True, 0.1), ("r", False, 0.1), ("r", True, -0.1)):
        T = stereo_transform(side, flip)
        expected = np.eye(4, dtype=np.float32)
        expected[0, 3] = tx
        np.testing.assert_array_equal(T, expected)


def test_the_constant_depth_photometric_is_the_objective_on_each_images_median_depth():
    """val/const_photometric (data without depth ground truth): L_p at scale 0 with every pixel at the
    per-image median of the prediction's depth and the same poses."""
    colors, disps, Ks, _, Ts = _scene()
    target = [colors[(0, s)] for s in range(4)]
    sources = [torch.stack([colors[(-1, 0)], colors[(1, 0)]], 1)]
    T = torch.stack([Ts[-1], Ts[1]], 1)
    objective = SelfSupervisedObjective(uniformizing_weight=0.0).bind_depth_range(DEFAULT_DEPTH_RANGE)
    torch.manual_seed(5)
    got = objective.constant_depth_photometric(disps[1], target, sources, T, Ks)  # a decoder-scale disparity is upsampled first
    _, depth = DEFAULT_DEPTH_RANGE.to_depth(torch.nn.functional.interpolate(disps[1], [H, W], mode="bilinear", align_corners=False))
    median = depth.flatten(1).median(1).values
    constant = DEFAULT_DEPTH_RANGE.to_disp(median.view(-1, 1, 1, 1).expand(-1, 1, H, W))
    torch.manual_seed(5)
    want = objective({0: HeadOutput(disp=constant)}, target, sources, T, Ks).terms["photometric/0"]
    torch.testing.assert_close(got, want, atol=1e-5, rtol=1e-4)
    torch.manual_seed(5)
    varied = objective({0: HeadOutput(disp=disps[0])}, target, sources, T, Ks).terms["photometric/0"]
    assert not torch.isclose(got, varied, atol=1e-4)  # it is not the prediction's own loss
