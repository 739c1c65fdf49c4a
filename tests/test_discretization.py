"""Discretisation heads: shapes, bins, temperature, gradients, gradcheck of the soft-argmax."""

from __future__ import annotations

import functools

import pytest
import torch

from depthbins.discretization import (
    AdaptiveBinsHead,
    ContinuousHead,
    SpacingIncreasingHead,
    UniformHead,
    sid_bins,
    soft_argmax,
    ud_bins,
)
from depthbins.geometry import depth_to_disp
from depthbins.networks import DepthNet

DISCRETE = {"ud": UniformHead, "sid": SpacingIncreasingHead, "addv": AdaptiveBinsHead}


@pytest.mark.parametrize("num_bins", [16, 32, 64, 128])
@pytest.mark.parametrize("strategy", ["continuous", "ud", "sid", "addv"])
def test_shapes_at_all_scales(strategy, num_bins):
    head = ContinuousHead if strategy == "continuous" else functools.partial(DISCRETE[strategy], num_bins=num_bins)
    net = DepthNet(head, pretrained=False)
    out = net(torch.rand(2, 3, 64, 192))
    assert sorted(out) == [0, 1, 2, 3]
    for s, o in out.items():
        h, w = 64 // 2**s, 192 // 2**s
        assert o.disp.shape == (2, 1, h, w)
        assert o.disp.min() >= 0 and o.disp.max() <= 1
        if strategy == "continuous":
            assert o.prob is None and o.bins is None
        else:
            prob = o.probabilities()
            assert prob.shape == (2, num_bins, h, w)
            assert o.bins.shape == (2, num_bins)
            torch.testing.assert_close(prob.sum(1), torch.ones(2, h, w))


def test_addv_bins_strictly_increasing_with_max_exactly_one():
    head = AdaptiveBinsHead(16, num_bins=128)
    out = head(torch.randn(4, 16, 8, 12))
    bins = out.bins
    assert (bins[:, 1:] > bins[:, :-1]).all()
    assert (bins.max(1).values == 1.0).all()
    assert (bins > 0).all()
    assert not torch.equal(bins[0], bins[1])  # adaptive: differs per image


def test_addv_equal_widths_reduce_to_ud_upper():
    head = AdaptiveBinsHead(4, num_bins=8)
    with torch.no_grad():
        head.bins.widths.weight.zero_()
        head.bins.widths.bias.zero_()
    bins = head(torch.randn(2, 4, 5, 5)).bins
    torch.testing.assert_close(bins, ud_bins(8, endpoints="upper").float().expand(2, 8))


def _entropy(p):
    return -(p * p.clamp_min(1e-12).log()).sum(1).mean()


def test_smaller_temperature_gives_lower_entropy():
    torch.manual_seed(0)
    feats = torch.randn(2, 16, 8, 8)
    entropies = []
    for tau in (1.0, 0.5, 0.1):
        head = AdaptiveBinsHead(16, num_bins=32, temperature=tau)
        torch.manual_seed(1)
        head.prob.logits.conv.reset_parameters()
        entropies.append(_entropy(head(feats).probabilities()).item())
    assert entropies[0] > entropies[1] > entropies[2]


def test_temperature_is_softmax_of_scaled_logits():
    head = AdaptiveBinsHead(8, num_bins=16, temperature=0.3)
    x = torch.randn(1, 8, 6, 6)
    logits = head.prob.logits(x)
    torch.testing.assert_close(head(x).probabilities(), torch.softmax(logits / 0.3, 1), atol=1e-6, rtol=1e-5)


def test_gradients_reach_both_addv_components():
    head = AdaptiveBinsHead(8, num_bins=16)
    x = torch.randn(2, 8, 6, 6, requires_grad=True)
    out = head(x)
    (out.disp * torch.randn_like(out.disp)).sum().backward()
    for name, p in head.named_parameters():
        assert p.grad is not None and p.grad.abs().sum() > 0, name


@pytest.mark.parametrize("bins_shape", ["per_image", "shared"])
def test_gradcheck_soft_argmax(bins_shape):
    prob = torch.softmax(torch.randn(2, 5, 3, 4, dtype=torch.float64), 1).requires_grad_()
    bins = torch.rand(2, 5, dtype=torch.float64) if bins_shape == "per_image" else torch.rand(5, dtype=torch.float64)
    bins.requires_grad_()
    assert torch.autograd.gradcheck(soft_argmax, (prob, bins))
    expected = (prob * (bins.expand(2, 5))[:, :, None, None]).sum(1, keepdim=True)
    torch.testing.assert_close(soft_argmax(prob, bins), expected)


def test_gradcheck_addv_head():
    head = AdaptiveBinsHead(3, num_bins=4, temperature=0.5).double()
    x = torch.randn(1, 3, 4, 5, dtype=torch.float64, requires_grad=True)
    assert torch.autograd.gradcheck(lambda t: head(t).disp, (x,))


def test_soft_argmax_rejects_mismatch():
    with pytest.raises(ValueError, match="do not match"):
        soft_argmax(torch.rand(2, 5, 3, 3), torch.rand(2, 4))


def test_ud_and_sid_bins():
    ud = ud_bins(5)
    torch.testing.assert_close(ud, torch.tensor([0.0, 0.25, 0.5, 0.75, 1.0], dtype=torch.float64))
    torch.testing.assert_close(ud_bins(4, endpoints="upper"), torch.tensor([0.25, 0.5, 0.75, 1.0], dtype=torch.float64))
    torch.testing.assert_close(ud_bins(4, endpoints="center"), torch.tensor([0.125, 0.375, 0.625, 0.875], dtype=torch.float64))
    # UD in depth space: equal steps in metres
    ud_depth = ud_bins(4, space="depth", min_depth=1.0, max_depth=10.0)
    depth = 1 / (0.01 + (10 - 0.01) * ud_depth)  # back through disp_to_depth's [0.1, 100] range
    torch.testing.assert_close(depth, torch.tensor([10.0, 7.0, 4.0, 1.0], dtype=torch.float64))
    sid = sid_bins(32)
    assert sid[0] == 0.0 and sid[-1] == 1.0 and (sid[1:] > sid[:-1]).all()
    # log-uniform in depth: constant ratio between consecutive depths
    depth = 1 / (0.01 + 9.99 * sid)
    ratios = depth[1:] / depth[:-1]
    torch.testing.assert_close(ratios, ratios.mean().expand_as(ratios))
    torch.testing.assert_close(sid_bins(8, min_depth=1, max_depth=80), depth_to_disp(80 * (1 / 80) ** (torch.arange(8, dtype=torch.float64) / 7)))
    with pytest.raises(ValueError, match="space"):
        ud_bins(4, space="log")


@pytest.mark.parametrize("cls", [UniformHead, SpacingIncreasingHead, AdaptiveBinsHead])
def test_invalid_bins_and_temperature_are_rejected(cls):
    with pytest.raises(ValueError, match="bins must be an integer >= 2"):
        cls(8, num_bins=1)
    with pytest.raises(ValueError, match=r"temperature \(tau\) must lie in \(0, 1\]"):
        cls(8, num_bins=8, temperature=0.0)
    with pytest.raises(ValueError, match=r"temperature"):
        cls(8, num_bins=8, temperature=1.5)


def test_fixed_bins_are_buffers_and_follow_dtype():
    head = UniformHead(4, num_bins=8).double()
    out = head(torch.randn(1, 4, 3, 3, dtype=torch.float64))
    assert out.bins.dtype == torch.float64
    assert "bin_values" in head.state_dict()
    assert [n for n, _ in head.named_parameters()] == ["prob.logits.conv.weight", "prob.logits.conv.bias"]


@pytest.mark.parametrize("size", [(5, 7), (16, 48)])
def test_bins_generator_pooled_conv_equals_conv_then_pool(size):
    gen = AdaptiveBinsHead(6, num_bins=16).bins.double()
    x = torch.randn(2, 6, *size, dtype=torch.float64, requires_grad=True)
    fast, literal = gen.pooled_conv(x), gen.literal_pooled_conv(x)
    torch.testing.assert_close(fast, literal, atol=1e-12, rtol=1e-10)
    g_fast = torch.autograd.grad(fast.sum(), x)[0]
    g_lit = torch.autograd.grad(literal.sum(), x)[0]
    torch.testing.assert_close(g_fast, g_lit, atol=1e-12, rtol=1e-10)


def test_uncertainty_zero_for_one_hot_and_maximal_for_uniform():
    import math

    from depthbins.discretization.uncertainty import bin_std, entropy

    N = 16
    bins = torch.linspace(0, 1, N).expand(2, N)
    onehot = torch.nn.functional.one_hot(torch.randint(0, N, (2, 4, 5)), N).permute(0, 3, 1, 2).float()
    assert entropy(onehot).abs().max() < 1e-6 and bin_std(onehot, bins).abs().max() < 1e-6
    uniform = torch.full((2, N, 4, 5), 1 / N)
    torch.testing.assert_close(entropy(uniform), torch.full((2, 1, 4, 5), math.log(N)))
    random = torch.softmax(torch.randn(2, N, 4, 5), 1)
    assert (entropy(random) < math.log(N)).all() and (entropy(random) > 0).all()
    torch.testing.assert_close(bin_std(uniform, bins), torch.full((2, 1, 4, 5), bins[0].std(unbiased=False).item()))
