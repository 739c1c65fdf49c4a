"""Discretisation heads: shapes, bins, temperature, gradients, gradcheck of the soft-argmax."""

from __future__ import annotations

import functools
import math
from functools import partial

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
from depthbins.geometry import DepthRange, disp_to_depth
from depthbins.losses import SelfSupervisedObjective
from depthbins.model import DepthPoseModel
from depthbins.networks import DepthNet, PoseNet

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
            prob = o.prob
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
        entropies.append(_entropy(head(feats).prob).item())
    assert entropies[0] > entropies[1] > entropies[2]


def test_temperature_is_softmax_of_scaled_logits():
    head = AdaptiveBinsHead(8, num_bins=16, temperature=0.3)
    x = torch.randn(1, 8, 6, 6)
    logits = head.prob.logits(x)
    torch.testing.assert_close(head(x).prob, torch.softmax(logits / 0.3, 1), atol=1e-6, rtol=1e-5)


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
    with pytest.raises(ValueError, match="soft_argmax takes prob"):
        soft_argmax(torch.rand(2, 5, 3, 3), torch.rand(2, 4))


def test_ud_and_sid_bins():
    default = DepthRange(0.1, 100.0)
    ud = ud_bins(5)
    torch.testing.assert_close(ud, torch.tensor([0.0, 0.25, 0.5, 0.75, 1.0], dtype=torch.float64))
    torch.testing.assert_close(ud_bins(4, endpoints="upper"), torch.tensor([0.25, 0.5, 0.75, 1.0], dtype=torch.float64))
    torch.testing.assert_close(ud_bins(4, endpoints="center"), torch.tensor([0.125, 0.375, 0.625, 0.875], dtype=torch.float64))
    # UD in depth space: equal steps in metres over the network's range, each decoding to its metres
    ud_depth = ud_bins(4, space="depth", depth_range=DepthRange(1.0, 10.0))
    depth = 1 / (0.1 + (1.0 - 0.1) * ud_depth)  # back through disp_to_depth with the same 1-10 m range
    torch.testing.assert_close(depth, torch.tensor([10.0, 7.0, 4.0, 1.0], dtype=torch.float64))
    with pytest.raises(ValueError, match="needs the network's depth_range"):
        ud_bins(4, space="depth")
    sid = sid_bins(32, default)
    assert sid[0] == 0.0 and sid[-1] == 1.0 and (sid[1:] > sid[:-1]).all()
    # log-uniform in depth: constant ratio between consecutive depths
    depth = 1 / (0.01 + 9.99 * sid)
    ratios = depth[1:] / depth[:-1]
    torch.testing.assert_close(ratios, ratios.mean().expand_as(ratios))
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


def test_the_default_range_gives_the_bins_of_the_first_release_bit_for_bit():
    """Before the range had one owner, SID/UD-in-depth converted with the fixed 0.1-100 m range:
    at that range (the default) the bins are unchanged, to the bit."""
    t = torch.arange(32, dtype=torch.float64) / 31
    old_sid = (1 / (100.0 * torch.exp(t * math.log(0.1 / 100.0))) - 1 / 100.0) / (1 / 0.1 - 1 / 100.0)
    old_sid[0], old_sid[-1] = 0.0, 1.0
    assert torch.equal(sid_bins(32, DepthRange(0.1, 100.0)), old_sid)
    old_ud = (1 / (100.0 + (0.1 - 100.0) * t) - 1 / 100.0) / (1 / 0.1 - 1 / 100.0)
    assert torch.equal(ud_bins(32, space="depth", depth_range=DepthRange(0.1, 100.0)), old_ud)
    net = DepthNet(partial(SpacingIncreasingHead, num_bins=32), pretrained=False)
    assert torch.equal(net.decoder.head(0).bin_values, old_sid.float())


@pytest.mark.parametrize("min_depth,max_depth", [(1.0, 80.0), (0.5, 50.0), (0.1, 100.0)])
def test_a_sid_bin_decodes_to_the_metres_it_names_in_the_runs_range(min_depth, max_depth):
    """DORN's SID depths d_n = max (min/max)^t_n, in the network's range: the network's own
    conversion of bin n gives d_n (with min_depth=1 max_depth=80 the bin for 1 m decoded to about
    9 m, and the one for 10 m to about 47 m, while the bins used the fixed 0.1-100 m range)."""
    net = DepthNet(partial(SpacingIncreasingHead, num_bins=8), pretrained=False, min_depth=min_depth, max_depth=max_depth)
    bins = net.decoder.head(0).bin_values.double()
    _, decoded = disp_to_depth(bins, min_depth, max_depth)
    named = max_depth * (min_depth / max_depth) ** (torch.arange(8, dtype=torch.float64) / 7)
    torch.testing.assert_close(decoded, named, rtol=1e-6, atol=0)
    ud = DepthNet(partial(UniformHead, num_bins=5, space="depth"), pretrained=False, min_depth=min_depth, max_depth=max_depth)
    _, decoded = ud.to_depth(ud.decoder.head(0).bin_values.double())
    torch.testing.assert_close(decoded, torch.linspace(max_depth, min_depth, 5, dtype=torch.float64), rtol=1e-6, atol=0)


def test_disagreeing_copies_of_the_depth_range_are_refused():
    with pytest.raises(ValueError, match=r"the SpacingIncreasingHead config has min_depth=0.1, but the depth network's range is 1.0–80.0 m"):
        DepthNet(partial(SpacingIncreasingHead, num_bins=8, min_depth=0.1, max_depth=100.0), pretrained=False, min_depth=1.0, max_depth=80.0)
    DepthNet(partial(SpacingIncreasingHead, num_bins=8, min_depth=1.0, max_depth=80.0), pretrained=False, min_depth=1.0, max_depth=80.0)  # an older config that agrees
    with pytest.raises(ValueError, match="needs the network's depth range"):
        SpacingIncreasingHead(8, num_bins=8)  # by hand, without a range: no silent 0.1-100 m
    with pytest.raises(ValueError, match=r"the objective \(loss.min_depth / loss.max_depth\) has min_depth=0.1"):
        DepthPoseModel(DepthNet(ContinuousHead, pretrained=False, min_depth=1.0, max_depth=80.0), PoseNet(pretrained=False),
                       SelfSupervisedObjective(min_depth=0.1, max_depth=80.0))
    model = DepthPoseModel(DepthNet(ContinuousHead, pretrained=False, min_depth=1.0, max_depth=80.0), PoseNet(pretrained=False), SelfSupervisedObjective())
    assert model.objective.depth_range == model.depth_net.depth_range == DepthRange(1.0, 80.0)
    with pytest.raises(RuntimeError, match="the objective has no depth range"):
        SelfSupervisedObjective()._range()
    with pytest.raises(ValueError, match="0 < min_depth < max_depth"):
        DepthRange(10.0, 1.0)


def test_fixed_bins_are_buffers_and_follow_dtype():
    head = UniformHead(4, num_bins=8).double()
    out = head(torch.randn(1, 4, 3, 3, dtype=torch.float64))
    assert out.bins.dtype == torch.float64
    assert "bin_values" in head.state_dict()
    assert [n for n, _ in head.named_parameters()] == ["prob.logits.conv.weight", "prob.logits.conv.bias"]


@pytest.mark.parametrize("channels_last", [False, True])
@pytest.mark.parametrize("size", [(2, 2), (2, 3), (5, 7), (16, 48)])
def test_bins_generator_pooled_conv_equals_conv_then_pool(size, channels_last):
    """The window means (no padding, two matrix products) equal conv-then-pool on the
    reflection-padded features, values and gradients, in either layout, down to 2×2 maps."""
    gen = AdaptiveBinsHead(6, num_bins=16).bins.double()
    x = torch.randn(2, 6, *size, dtype=torch.float64)
    if channels_last:
        x = x.contiguous(memory_format=torch.channels_last)
    x.requires_grad_(True)
    fast, literal = gen.pooled_conv(x), gen.conv(x).mean(dim=(2, 3), keepdim=True)  # the paper's order: conv, then pooling
    torch.testing.assert_close(fast, literal, atol=1e-12, rtol=1e-10)
    g = torch.randn_like(fast)
    g_fast = torch.autograd.grad(fast, x, g)[0]
    g_lit = torch.autograd.grad(literal, x, g)[0]
    torch.testing.assert_close(g_fast, g_lit, atol=1e-12, rtol=1e-10)
    assert g_fast.is_contiguous(memory_format=torch.channels_last if channels_last else torch.contiguous_format)


@pytest.mark.parametrize("activation", ["elu", "relu"])
def test_bins_generator_with_an_activation_pools_after_it(activation):
    """``hidden_activation`` sits between the conv and the pooling (the paper's order), so the
    widths are those of GAP(act(conv(X))), not of act(GAP(conv(X)))."""
    gen = AdaptiveBinsHead(6, num_bins=8, hidden_activation=activation).bins.double()
    x = torch.randn(2, 6, 5, 7, dtype=torch.float64)
    paper = torch.sigmoid(gen.widths(gen.act(gen.conv(x)).mean(dim=(2, 3), keepdim=True))).flatten(1)
    swapped = torch.sigmoid(gen.widths(gen.act(gen.conv(x).mean(dim=(2, 3), keepdim=True)))).flatten(1)
    assert (paper - swapped).abs().max() > 1e-3  # the two orders differ on these features
    torch.testing.assert_close(gen.relative_widths(x), paper, atol=1e-12, rtol=1e-10)


@pytest.mark.parametrize("head", ["addv", "ud"])
def test_zero_logits_init_starts_from_an_exactly_uniform_volume(head):
    """``logits_init=zero``: the probability estimator's convolution is zero, so the volume is
    exactly 1/N everywhere, the disparity the mean of the bins, and L_u (|·|) 0 at the start."""
    from depthbins.losses import uniformizing_loss

    N = 16
    cls = AdaptiveBinsHead if head == "addv" else UniformHead
    out = cls(6, num_bins=N, logits_init="zero")(torch.randn(2, 6, 5, 7))
    torch.testing.assert_close(out.prob, torch.full_like(out.prob, 1 / N), atol=0, rtol=0)
    torch.testing.assert_close(out.disp, out.bins.mean(1).view(2, 1, 1, 1).expand_as(out.disp), atol=1e-6, rtol=0)
    assert uniformizing_loss(out.prob).item() == pytest.approx(0.0, abs=1e-7)
    with pytest.raises(ValueError, match="logits_init must be one of"):
        cls(6, num_bins=N, logits_init="ones")


@pytest.mark.parametrize("head", ["addv", "ud", "sid", "per_pixel"])
def test_a_1x1_logits_kernel_gives_each_pixel_a_volume_of_its_own_features(head):
    """``logits_kernel=1``: the volume is ``softmax((W x + b) / τ)`` pixel by pixel, so changing one
    pixel's features moves that pixel's volume only; the 3×3 default moves its neighbours' too."""
    from depthbins.discretization import PerPixelBinsHead

    cls = {**DISCRETE, "per_pixel": PerPixelBinsHead}[head]
    kwargs = {"depth_range": DepthRange(0.1, 100.0)} if head in ("ud", "sid") else {}
    torch.manual_seed(0)
    x = torch.randn(2, 6, 5, 7, dtype=torch.float64)
    moved = x.clone()
    moved[:, :, 2, 3] += 1.0
    for kernel, reach in ((1, 1), (3, 9)):
        net = cls(6, num_bins=8, temperature=0.5, logits_kernel=kernel, **kwargs).double()
        assert net.prob.logits.conv.weight.shape == (8, 6, kernel, kernel)
        prob = net(x).prob
        changed = (net(moved).prob - prob).abs().amax(dim=(0, 1)) > 1e-12
        assert int(changed.sum()) == reach and bool(changed[2, 3])
    net = cls(6, num_bins=8, temperature=0.5, logits_kernel=1, **kwargs).double()
    w, b = net.prob.logits.conv.weight.flatten(1), net.prob.logits.conv.bias
    expected = torch.softmax((torch.einsum("nc,bchw->bnhw", w, x) + b.view(1, -1, 1, 1)) / 0.5, dim=1)
    torch.testing.assert_close(net(x).prob, expected, atol=1e-12, rtol=1e-10)
    with pytest.raises(ValueError, match=r"logits_kernel must be one of \(3, 1\), got 5"):
        cls(6, num_bins=8, logits_kernel=5, **kwargs)


def test_uncertainty_zero_for_one_hot_and_maximal_for_uniform():
    import math

    from depthbins.uncertainty.sources import bin_std, entropy

    N = 16
    bins = torch.linspace(0, 1, N).expand(2, N)
    onehot = torch.nn.functional.one_hot(torch.randint(0, N, (2, 4, 5)), N).permute(0, 3, 1, 2).float()
    assert entropy(onehot).abs().max() < 1e-6 and bin_std(onehot, bins).abs().max() < 1e-6
    uniform = torch.full((2, N, 4, 5), 1 / N)
    torch.testing.assert_close(entropy(uniform), torch.full((2, 1, 4, 5), math.log(N)))
    random = torch.softmax(torch.randn(2, N, 4, 5), 1)
    assert (entropy(random) < math.log(N)).all() and (entropy(random) > 0).all()
    torch.testing.assert_close(bin_std(uniform, bins), torch.full((2, 1, 4, 5), bins[0].std(unbiased=False).item()))


@pytest.mark.parametrize("placement", ["edges", "centers"])
def test_per_pixel_bins_are_increasing_in_0_1_at_every_pixel_and_the_disparity_is_their_soft_argmax(placement):
    from depthbins.discretization import PerPixelBinsHead

    torch.manual_seed(0)
    head = PerPixelBinsHead(16, num_bins=8, placement=placement)
    x = torch.randn(2, 16, 6, 10)
    out = head(x)
    assert out.bins.shape == out.prob.shape == (2, 8, 6, 10) and out.disp.shape == (2, 1, 6, 10)
    assert (out.bins.diff(dim=1) > 0).all() and (out.bins > 0).all() and (out.bins <= 1).all()
    if placement == "edges":
        torch.testing.assert_close(out.bins[:, -1], torch.ones(2, 6, 10))
    torch.testing.assert_close(out.disp, (out.prob * out.bins).sum(1, keepdim=True))  # Eq. 6, pixel by pixel
    widths = torch.sigmoid(head.widths(x))  # the bins follow the pixel's own widths
    edges = widths.cumsum(1)
    torch.testing.assert_close(out.bins, ((edges - 0.5 * widths) if placement == "centers" else edges) / edges[:, -1:])
    with pytest.raises(ValueError, match="placement must be one of"):
        PerPixelBinsHead(16, 8, placement="middle")


def test_gradcheck_per_pixel_head_and_its_uncertainty_equals_the_two_pass_form():
    from depthbins.discretization import PerPixelBinsHead
    from depthbins.uncertainty.sources import bin_std

    torch.manual_seed(0)
    head = PerPixelBinsHead(4, num_bins=5).double()
    x = torch.randn(1, 4, 3, 4, dtype=torch.float64, requires_grad=True)
    assert torch.autograd.gradcheck(lambda f: head(f).disp, (x,))
    with torch.no_grad():
        out = head(x)
    two_pass = (out.prob * (out.bins - out.disp).square()).sum(1, keepdim=True).sqrt()
    torch.testing.assert_close(bin_std(out.prob, out.bins), two_pass, rtol=1e-10, atol=1e-12)


@pytest.mark.slow
@pytest.mark.parametrize("strategy", ["addv", "per_pixel"])
def test_the_compiled_volume_gives_the_eager_values_and_gradients(strategy):
    """``accel.compile`` (``model.compile``): the discrete heads' softmax + soft-argmax through
    torch.compile (inductor) in training — the same volume, disparity and float64 gradients of the
    head's input and parameters, with the gradient the uniformizing loss sends to the volume as well
    as the soft-argmax's; evaluation stays eager."""
    import copy

    from depthbins.discretization import PerPixelBinsHead
    from depthbins.losses.uniformizing import uniformizing_loss

    torch.manual_seed(0)
    cls = AdaptiveBinsHead if strategy == "addv" else PerPixelBinsHead
    eager = cls(6, num_bins=8, temperature=0.5).double().train()
    comp = copy.deepcopy(eager)
    net = DepthNet(partial(cls, num_bins=8), pretrained=False, scales=[0])
    DepthPoseModel(net, PoseNet(pretrained=False), SelfSupervisedObjective(), compile=True)
    assert net.decoder.head(0).compile_volume  # the model's switch reaches the heads
    comp.compile_volume = True
    x = torch.randn(2, 6, 5, 7, dtype=torch.float64).contiguous(memory_format=torch.channels_last)
    valid = torch.rand(2, 5, 7) > 0.3
    grads = {}
    for name, head in (("eager", eager), ("compiled", comp)):
        leaf = x.clone().requires_grad_()
        out = head(leaf)
        loss = (out.disp * torch.linspace(0, 1, 35, dtype=torch.float64).view(1, 1, 5, 7)).sum() + uniformizing_loss(out.prob, valid)
        loss.backward()
        grads[name] = (out.disp.detach(), out.prob.detach(), leaf.grad, *[p.grad for p in head.parameters()])
    for e, c in zip(grads["eager"], grads["compiled"]):
        torch.testing.assert_close(c, e, rtol=1e-9, atol=1e-12)
    from depthbins.compiling import compiled
    from depthbins.discretization.base import volume

    assert compiled(volume).compiled is not None  # inductor compiled it (no fallback to eager)
    comp.eval()
    with torch.no_grad():
        torch.testing.assert_close(comp(x).disp, grads["eager"][0])
