"""The inference copy of the depth net (folded BatchNorm, channels-last) and scale selection."""

from __future__ import annotations

import pytest
import torch
import torch.nn as nn

from depthbins.discretization import AdaptiveBinsHead, ContinuousHead, UniformHead
from depthbins.networks import DepthNet
from depthbins.networks.inference import conv_bn_pairs, fold_batch_norms, inference_copy

HEADS = {"continuous": ContinuousHead, "ud": UniformHead, "addv": AdaptiveBinsHead}


def _net(strategy: str) -> DepthNet:
    torch.manual_seed(0)
    net = DepthNet(HEADS[strategy], pretrained=False)
    for m in net.modules():  # trained-looking statistics, so that folding has something to fold
        if isinstance(m, nn.BatchNorm2d):
            m.running_mean.uniform_(-0.5, 0.5)
            m.running_var.uniform_(0.5, 2.0)
            m.weight.data.uniform_(0.5, 1.5)
            m.bias.data.uniform_(-0.2, 0.2)
    return net.eval()


@pytest.mark.parametrize("strategy", list(HEADS))
def test_inference_copy_equals_eager(strategy):
    net = _net(strategy)
    fast = inference_copy(net)
    x = torch.rand(2, 3, 64, 192)
    with torch.no_grad():
        eager = net(x)[0]
        out = fast(x, scales=(0,))[0]
    torch.testing.assert_close(out.disp, eager.disp, atol=1e-6, rtol=0)
    if eager.prob is not None:
        torch.testing.assert_close(out.prob, eager.prob, atol=1e-6, rtol=0)
        torch.testing.assert_close(out.bins, eager.bins, atol=1e-6, rtol=0)


def test_inference_copy_folds_every_batch_norm_and_leaves_the_original_alone():
    net = _net("addv")
    before = {k: v.clone() for k, v in net.state_dict().items()}
    trainable = [p.requires_grad for p in net.parameters()]
    fast = inference_copy(net)
    assert not any(isinstance(m, nn.BatchNorm2d) for m in fast.modules())
    assert sum(isinstance(m, nn.BatchNorm2d) for m in net.modules()) == 20 == len(conv_bn_pairs(net.encoder))
    assert not any(p.requires_grad for p in fast.parameters())
    assert [p.requires_grad for p in net.parameters()] == trainable and any(trainable)
    assert fast.encoder.encoder.conv1.weight.is_contiguous(memory_format=torch.channels_last)
    assert fast.decoder.head(0).prob.logits.conv.weight.is_contiguous(memory_format=torch.channels_last)
    for k, v in net.state_dict().items():
        assert torch.equal(v, before[k]), k


def test_fold_batch_norms_is_the_affine_identity():
    conv, bn = nn.Conv2d(3, 4, 3, bias=False), nn.BatchNorm2d(4)
    bn.running_mean.uniform_(-1, 1), bn.running_var.uniform_(0.5, 2), bn.weight.data.uniform_(0.5, 2), bn.bias.data.uniform_(-1, 1)
    seq = nn.Sequential(conv, bn).eval()
    x = torch.randn(2, 3, 8, 8)
    expected = seq(x)
    fold_batch_norms(seq)
    assert isinstance(seq[1], nn.Identity)
    torch.testing.assert_close(seq(x), expected, atol=1e-5, rtol=1e-5)
    # y = γ (conv(x) − μ) / √(σ² + ε) + β, by hand
    scale = bn.weight / torch.sqrt(bn.running_var + bn.eps)
    torch.testing.assert_close(seq[0].weight, conv.weight * scale[:, None, None, None])
    torch.testing.assert_close(seq[0].bias, bn.bias - bn.running_mean * scale)


def test_scales_select_heads():
    net = _net("addv")
    x = torch.rand(1, 3, 64, 192)
    with torch.no_grad():
        full = net(x)
        only = net(x, scales=(0, 2))
    assert set(full) == {0, 1, 2, 3} and set(only) == {0, 2}
    torch.testing.assert_close(only[0].disp, full[0].disp, atol=0, rtol=0)
    torch.testing.assert_close(only[2].disp, full[2].disp, atol=0, rtol=0)
    coarse = DepthNet(ContinuousHead, pretrained=False, scales=(0, 1))
    with pytest.raises(ValueError, match=r"scales \[3\] have no head; this decoder has heads at \[0, 1\]"):
        coarse(x, scales=(0, 3))


def test_module_runs_tests_on_a_fresh_unsaved_inference_copy():
    from functools import partial

    from depthbins.lightning.module import DepthModule
    from depthbins.losses.objective import SelfSupervisedObjective
    from depthbins.networks import PoseNet

    module = DepthModule(DepthNet(ContinuousHead, pretrained=False), PoseNet(pretrained=False), SelfSupervisedObjective(), partial(torch.optim.Adam, lr=1e-4))
    keys = set(module.state_dict())
    net = module.inference_net()
    assert net is not module.depth_net and module.inference_net() is net
    assert set(module.state_dict()) == keys  # not a submodule: checkpoints are unchanged
    module.on_test_start()  # weights may have been loaded since: a new copy
    assert module.inference_net() is not net
    module.fast_inference = False
    assert module.inference_net() is module.depth_net


@pytest.mark.parametrize("shape", [(2, 100), (128, 96), (3, 5000)])
@pytest.mark.parametrize("channels_last", [False, True])
def test_border_fixed_conv_equals_reflection_pad_then_conv(shape, channels_last):
    from depthbins.networks.inference import BorderFixedConv3x3
    from depthbins.layers import Conv3x3

    torch.manual_seed(0)
    layer = Conv3x3(5, 7)
    x = torch.randn(2, 5, *shape)
    fast = BorderFixedConv3x3(layer)
    if channels_last:
        x, fast = x.contiguous(memory_format=torch.channels_last), fast.to(memory_format=torch.channels_last)
    with torch.no_grad():
        torch.testing.assert_close(fast(x), layer(x), atol=1e-5, rtol=1e-5)
    assert [n for n, _ in fast.named_parameters()] == [n for n, _ in layer.named_parameters()]


def test_inference_copy_folds_the_temperature_and_replaces_reflection_convs():
    from depthbins.networks.inference import BorderFixedConv3x3
    from depthbins.layers import Conv3x3

    net = _net("addv")
    fast = inference_copy(net)
    assert net.decoder.head(0).prob.temperature == 0.5 and fast.decoder.head(0).prob.temperature == 1.0
    torch.testing.assert_close(fast.decoder.head(0).prob.logits.conv.weight, net.decoder.head(0).prob.logits.conv.weight * 2)
    assert not any(type(m) is Conv3x3 for m in fast.modules())
    assert sum(isinstance(m, BorderFixedConv3x3) for m in fast.modules()) == sum(type(m) is Conv3x3 for m in net.modules()) > 10
