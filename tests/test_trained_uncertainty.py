"""Poggi et al.'s trainable uncertainties (Log, Self-Teaching, Drop, Boot/Snap) on every head, and the
calibration in metres: known values, reductions to the plain loss, zero sources, and the errors."""

from __future__ import annotations

import functools
import math

import pytest
import torch

from depthbins.discretization import AdaptiveBinsHead, ContinuousHead
from depthbins.discretization.base import HeadOutput
from depthbins.uncertainty.sources import SOURCES, Trained, UncertaintyInputs, compute_sources, distributions, resolve_sources
from depthbins.geometry.disparity import DepthRange, disp_to_depth
from depthbins.losses import SelfSupervisedObjective
from depthbins.losses.likelihood import SelfTeachingObjective, laplacian_nll
from depthbins.metrics.calibration import LEVELS, BinVolume, CalibrationMetric, Gaussian, Laplace, nearest_pixels, score_pixels
from depthbins.networks import DepthNet
from depthbins.networks.depth_decoder import sampling_dropout

HEADS = {"continuous": ContinuousHead, "addv": functools.partial(AdaptiveBinsHead, num_bins=8, temperature=0.5)}


def _net(head="addv", seed=0, **kw) -> DepthNet:
    torch.manual_seed(seed)
    return DepthNet(HEADS[head], pretrained=False, **kw)


# ------------------------------------------------------------------ the decoder's σ and dropout
@pytest.mark.parametrize("head", sorted(HEADS))
@pytest.mark.parametrize("activation", ["exp", "softplus"])
def test_every_head_carries_a_sigma_that_starts_at_one_and_leaves_monodepth2s_names(head, activation):
    plain, with_sigma = _net(head), _net(head, sigma=activation)
    names = set(dict(plain.named_parameters()))
    assert names <= set(dict(with_sigma.named_parameters()))  # Monodepth2's names unchanged; σ's after the heads
    with_sigma.load_state_dict(plain.state_dict(), strict=False)
    x = torch.rand(2, 3, 64, 96)
    outs, ref = with_sigma(x), plain(x)
    for s, out in outs.items():
        assert out.sigma.shape == (2, 1, 64 >> s, 96 >> s) and torch.allclose(out.sigma, torch.ones_like(out.sigma), atol=1e-6)
        assert torch.equal(out.disp, ref[s].disp) and ref[s].sigma is None
    outs[0].sigma.mean().backward()  # σ is trained
    assert with_sigma.decoder.decoder[14].conv.weight.grad is not None  # scale 0's σ convolution (after 10 blocks, 4 heads)


def test_bad_sigma_and_dropout_values_are_refused_naming_the_key():
    with pytest.raises(ValueError, match="model.depth_net.sigma must be null or one of"):
        _net(sigma="relu")
    with pytest.raises(ValueError, match=r"model.depth_net.dropout must lie in \[0, 1\)"):
        _net(dropout=1.0)


def test_dropout_samples_differ_only_inside_sampling_dropout_and_not_at_all_with_p_zero():
    x = torch.rand(1, 3, 64, 96)
    net = _net(dropout=0.3).eval()
    a, b = net(x, scales=(0,))[0].disp, net(x, scales=(0,))[0].disp
    assert torch.equal(a, b)  # eval: no dropout
    with sampling_dropout(net):
        c, d = net(x, scales=(0,))[0].disp, net(x, scales=(0,))[0].disp
        assert not torch.equal(c, d) and not net.training
    assert not net.decoder.sampling
    zero = _net(dropout=0.0).eval()
    with sampling_dropout(zero):
        assert torch.equal(zero(x, scales=(0,))[0].disp, zero(x, scales=(0,))[0].disp)


# ------------------------------------------------------------------ Log
def _batch(B=2, H=32, W=64, S=2):
    torch.manual_seed(1)
    target = [torch.rand(B, 3, H >> s, W >> s) for s in range(4)]
    sources = [torch.rand(B, S, 3, H >> s, W >> s) for s in range(4)]
    K = torch.tensor([[0.58 * W, 0, 0.5 * W, 0], [0, 1.92 * H, 0.5 * H, 0], [0, 0, 1, 0], [0, 0, 0, 1.0]]).expand(B, 4, 4)
    T = torch.eye(4).expand(B, S, 4, 4).clone()
    T[..., 0, 3] = 0.05
    return target, sources, [K] * 4, T


def _outputs(sigma=None, B=2, H=32, W=64, N=8):
    torch.manual_seed(2)
    out = {}
    for s in range(4):
        prob = torch.softmax(torch.randn(B, N, H >> s, W >> s), 1)
        bins = torch.sort(torch.rand(B, N), 1).values
        out[s] = HeadOutput(disp=(prob * bins[:, :, None, None]).sum(1, keepdim=True), prob=prob, bins=bins,
                            sigma=None if sigma is None else torch.full((B, 1, H >> s, W >> s), float(sigma)))
    return out


def test_log_with_sigma_one_is_todays_loss_and_a_larger_sigma_is_pe_over_sigma_plus_log_sigma():
    target, sources, K, T = _batch()
    rng = torch.get_rng_state()
    plain = SelfSupervisedObjective().bind_depth_range(DepthRange(0.1, 100.0))(_outputs(), target, sources, T, K)
    torch.set_rng_state(rng)
    log = SelfSupervisedObjective(log_likelihood=True).bind_depth_range(DepthRange(0.1, 100.0))(_outputs(sigma=1.0), target, sources, T, K)
    assert abs(log.loss.item() - plain.loss.item()) < 1e-6
    assert log.terms["photometric/0"] == plain.terms["photometric/0"] and torch.allclose(log.terms["log_likelihood/0"], plain.terms["photometric/0"])
    torch.set_rng_state(rng)
    two = SelfSupervisedObjective(log_likelihood=True).bind_depth_range(DepthRange(0.1, 100.0))(_outputs(sigma=2.0), target, sources, T, K)
    for s in range(4):
        assert two.terms[f"log_likelihood/{s}"].item() == pytest.approx(plain.terms[f"photometric/{s}"].item() / 2 + math.log(2.0), rel=1e-5)
    assert laplacian_nll(torch.tensor(3.0), torch.tensor(3.0)).item() == pytest.approx(1 + math.log(3.0))
    with pytest.raises(ValueError, match="loss.log_likelihood=true needs the decoder's σ: model.depth_net.sigma=exp"):
        SelfSupervisedObjective(log_likelihood=True).bind_depth_range(DepthRange(0.1, 100.0))(_outputs(), target, sources, T, K)


# ------------------------------------------------------------------ Self-Teaching
@pytest.mark.parametrize("student, teacher", [("addv", "addv"), ("continuous", "addv")])
def test_a_student_equal_to_its_teacher_has_zero_depth_loss_and_learns_sigma(student, teacher):
    net = _net(student, sigma="exp")
    objective = SelfTeachingObjective(teacher="unused.ckpt", uniformizing_weight=0.0).bind_depth_range(net.depth_range)
    x = torch.rand(2, 3, 64, 96)
    outs = net(x)
    same = {s: o.disp.detach() for s, o in outs.items()}
    loss = objective.teach(outs, same)
    assert loss.loss.item() == pytest.approx(0.0, abs=1e-7) and all(loss.terms[f"l1/{s}"] == 0 for s in range(4))
    other = _net(teacher, seed=1)(x)
    shifted = objective.teach(outs, {s: o.disp.detach() for s, o in other.items()})
    assert shifted.loss.item() > 0
    shifted.loss.backward()
    assert net.decoder.decoder[-1].conv.weight.grad.abs().sum() > 0  # σ learns
    finest = SelfTeachingObjective(teacher="unused.ckpt", teach_scales="finest").teach(net(x), same)
    assert set(k for k in finest.terms if k.startswith("self/")) == {"self/0"}


def test_self_teaching_refuses_a_missing_teacher_and_a_student_without_sigma():
    with pytest.raises(ValueError, match="give loss.teacher=<a depthbins-train checkpoint>"):
        SelfTeachingObjective(teacher=None)
    with pytest.raises(ValueError, match="loss.teach_scales must be one of"):
        SelfTeachingObjective(teacher="t.ckpt", teach_scales="some")
    with pytest.raises(ValueError, match="needs the student's σ"):
        SelfTeachingObjective(teacher="t.ckpt").teach(_outputs(), torch.rand(2, 1, 32, 64))


# ------------------------------------------------------------------ the sources
def test_the_new_sources_known_values_and_choice_rules():
    B, M, H, W = 1, 4, 2, 3
    to_depth = lambda d: disp_to_depth(d, 0.1, 100.0)  # noqa: E731
    samples = torch.arange(B * M * H * W, dtype=torch.float32).reshape(B, M, H, W) / 10
    sigma = torch.full((B, 1, H, W), 0.5)
    x = UncertaintyInputs(samples[:, :1], to_depth=to_depth, sigma=sigma, samples=samples, sigmas=sigma.expand(B, M, H, W))
    got = compute_sources(("log", "self", "drop", "boot", "snap", "boot+log"), x)
    assert torch.equal(got["log"], sigma) and torch.equal(got["self"], sigma)
    assert torch.allclose(got["drop"], samples.std(1, keepdim=True)) and torch.equal(got["boot"], got["snap"])  # unbiased, as torch.var
    spread = 0.5 * (10.0 - 0.01)  # σ in normalised disparity → scaled
    assert torch.allclose(got["boot+log"], (M * spread**2 + samples.var(1, keepdim=True)).sqrt(), rtol=1e-5)  # var + Σ σ², mono-uncertainty's
    one = UncertaintyInputs(samples[:, :1], to_depth=to_depth, samples=samples[:, :1])
    assert torch.equal(compute_sources(("boot",), one)["boot"], torch.zeros(B, 1, H, W))  # one member: a zero source

    log = Trained(sigma="log", dropout=0.2)
    assert resolve_sources("auto", True, trained=log) == ("entropy", "std", "depth_std", "log", "drop")
    assert resolve_sources("auto", False, trained=Trained(ensemble=1)) == ("boot",)
    assert resolve_sources("all", False, trained=log) == ("post", "log", "drop")
    with pytest.raises(ValueError, match=r"self reads the σ of a model trained with trained_uncertainty=self \(this one was trained with trained_uncertainty=log\)"):
        resolve_sources("self", False, trained=log)
    with pytest.raises(ValueError, match=r"log reads the σ .* \(this one predicts no σ\)"):
        resolve_sources("log", True)
    with pytest.raises(ValueError, match=r"boot evaluates an ensemble: give ensemble=\[<checkpoint>, …\]"):
        resolve_sources("snap,boot", True)
    with pytest.raises(ValueError, match="samples one model's dropout; it does not combine with an ensemble"):
        resolve_sources("drop,boot", True, trained=Trained(ensemble=2))
    assert {n for n, s in SOURCES.items() if s.distribution is not None} >= {"depth_std", "log", "self", "drop", "boot", "snap"}


def _module(head="addv", **net_kw):
    from depthbins.lightning.module import DepthModule
    from depthbins.networks import PoseNet

    torch.manual_seed(0)
    return DepthModule(_net(head, **net_kw), PoseNet(pretrained=False), SelfSupervisedObjective(), optimizer=torch.optim.Adam, uncertainty="none").eval()


def test_drop_with_dropout_zero_and_boot_over_one_checkpoint_give_zero_sources_and_the_scored_depth_is_the_mean():
    x = torch.rand(2, 3, 64, 96)
    zero = _module(dropout=0.0)
    scaled, maps, dists = zero.predict_with_uncertainty(x, ("drop",))
    assert torch.equal(maps["drop"], torch.zeros_like(maps["drop"])) and isinstance(dists["drop"], Gaussian)
    assert torch.allclose(scaled, zero.depth_net.to_depth(zero.predict_disp(x))[0])
    drop = _module(dropout=0.3)
    drop.drop_samples = 5
    torch.manual_seed(3)
    scaled, maps, _ = drop.predict_with_uncertainty(x, ("drop",))
    assert maps["drop"].min() >= 0 and maps["drop"].max() > 0
    plain = drop.depth_net.to_depth(drop.predict_disp(x))[0]
    assert not torch.equal(scaled, plain)  # the mean of the passes, not the plain pass
    drop._drop_calls = 0  # as at the start of a test run: the same masks again, whatever the global RNG did since
    torch.manual_seed(123)
    again, maps_again, _ = drop.predict_with_uncertainty(x, ("drop",))
    assert torch.equal(again, scaled) and torch.equal(maps_again["drop"], maps["drop"])
    boot = _module()
    boot.set_ensemble([])
    boot.set_uncertainty("boot")
    scaled, maps, _ = boot.predict_with_uncertainty(x, ("boot",))
    assert torch.equal(maps["boot"], torch.zeros_like(maps["boot"]))
    two = _module()
    two.set_ensemble([_net()])  # the same weights (seed 0): still zero; another seed would not be
    assert two.predict_with_uncertainty(x, ("boot",))[1]["boot"].abs().max() < 1e-6


def test_an_ensemble_of_another_head_or_sigma_is_refused_naming_the_member():
    module = _module()
    with pytest.raises(ValueError, match="ensemble member 2 is a ContinuousHead over 0.1-100 m, the first a AdaptiveBinsHead of 8 bins"):
        module.set_ensemble([_net("continuous")])
    with pytest.raises(ValueError, match=r"ensemble member 3 is .* with σ \(exp\)"):
        module.set_ensemble([_net(), _net(sigma="exp")])


# ------------------------------------------------------------------ calibration
@pytest.mark.parametrize("kind, seed", [("laplace", 0), ("gaussian", 1), ("laplace", 2)])
def test_a_toy_with_known_sigma_reaches_the_nominal_coverage_to_one_percent(kind, seed):
    g = torch.Generator().manual_seed(seed)
    K = 200_000
    mean = 0.2 + torch.rand(1, 1, 1, K, generator=g)
    scale = 0.005 + 0.05 * torch.rand(1, 1, 1, K, generator=g)
    noise = torch.distributions.Laplace(0.0, 1.0).sample((K,)) if kind == "laplace" else torch.randn(K, generator=g)
    factor = 3.0  # the evaluation's depth factor (a median ratio): the GT lives in metres, the distribution in network units
    disp = mean.flatten() + noise * scale.flatten()
    keep = disp > 0
    gt = factor / disp[keep]
    dist = (Laplace if kind == "laplace" else Gaussian)(mean, scale)
    covered, nll = score_pixels(dist, 0, torch.zeros(int(keep.sum()), dtype=torch.long), torch.arange(K)[keep], gt, factor)
    assert torch.allclose(covered / keep.sum(), torch.tensor(LEVELS, dtype=torch.float64), atol=0.01)
    assert torch.isfinite(nll).all()


def test_a_volume_that_is_a_delta_at_the_ground_truth_covers_it_at_every_level_and_a_wrong_one_at_none():
    N, H, W = 8, 4, 5
    depths = torch.linspace(2.0, 40.0, N)[None]
    which = torch.randint(0, N, (1, 1, H, W), generator=torch.Generator().manual_seed(0))
    delta = torch.zeros(1, N, H, W).scatter_(1, which, 1.0)
    gt = depths[0][which.flatten()]
    ys, xs = nearest_pixels(torch.arange(H * W), (H, W), (H, W))
    covered, nll = score_pixels(BinVolume(delta, depths), 0, ys, xs, gt, 1.0)
    assert torch.equal(covered, torch.full((len(LEVELS),), float(H * W), dtype=torch.float64)) and torch.isfinite(nll).all()
    wrong = torch.zeros(1, N, H, W).scatter_(1, (which + 1) % N, 1.0)
    assert score_pixels(BinVolume(wrong, depths), 0, ys, xs, gt, 1.0)[0].sum() == 0
    uniform = torch.full((1, N, H, W), 1.0 / N)  # the median of 8 equal bins: the 4th; the central 95 %: all bins
    covered, _ = score_pixels(BinVolume(uniform, depths), 0, ys, xs, gt, 1.0)
    assert covered[-1] == H * W


def test_the_calibration_metric_pools_pixels_and_the_eigen_metric_scores_the_volume_through_its_sources():
    from depthbins.metrics.eigen_metric import EigenDepthMetric

    metric = CalibrationMetric(["a"])
    metric.update("a", Laplace(torch.ones(1, 1, 1, 2), torch.full((1, 1, 1, 2), 1e-9)), 0, torch.zeros(2, dtype=torch.long), torch.arange(2),
                  torch.tensor([1.0, 2.0]), 1.0)  # GT at the mean, and far from it
    out = metric.compute()
    assert out["cover50/a"].item() == 0.5 and out["nll/a"].item() <= -math.log(1e-6) + 1e-9
    # a discrete head's volume that is a delta at a bin: after median scaling that bin is the GT, covered at every level
    N, H, W = 16, 24, 40
    bins = torch.linspace(0.0, 1.0, N)[None]
    to_depth = lambda d: disp_to_depth(d, 0.1, 100.0)  # noqa: E731
    gt_depth = torch.full((H, W), 10.0)
    nearest = (to_depth(bins)[1][0] - 10.0).abs().argmin()
    prob = torch.zeros(1, N, H, W).index_fill_(1, nearest, 1.0)
    inputs = UncertaintyInputs(to_depth((prob * bins[:, :, None, None]).sum(1, keepdim=True))[0], prob, bins, to_depth)
    eigen = EigenDepthMetric(uncertainty_sources=("depth_std",), calibration_sources=("depth_std",), crop="none")
    eigen.update(inputs.scaled, [gt_depth], [0], compute_sources(("depth_std",), inputs), distributions(("depth_std",), inputs, inputs.scaled))
    result = eigen.compute()
    assert result["cover50/depth_std"].item() == result["cover95/depth_std"].item() == 1.0
    assert torch.isfinite(result["nll/depth_std"]) and "ause_abs_rel/depth_std" in result
