"""The uncertainty sources: known values, the registry, and the choice rules with their errors."""

from __future__ import annotations

import math

import pytest
import torch

from depthbins.uncertainty.sources import SOURCES, UncertaintyInputs, compute_sources, resolve_sources, uncertainty_source
from depthbins.geometry.disparity import disp_to_depth


def _inputs(prob, bins):
    scaled = disp_to_depth((prob * bins[:, :, None, None]).sum(1, keepdim=True), 0.1, 100.0)[0]
    return UncertaintyInputs(scaled, prob, bins, lambda d: disp_to_depth(d, 0.1, 100.0), scaled.flip(-1).flip(-1))


def test_known_values():
    N = 8
    bins = torch.linspace(0, 1, N)[None]
    uniform = torch.full((1, N, 2, 3), 1 / N)
    onehot = torch.zeros(1, N, 2, 3)
    onehot[:, 5] = 1
    u = compute_sources(("entropy", "std", "depth_std", "post"), _inputs(uniform, bins))
    assert torch.allclose(u["entropy"], torch.full((1, 1, 2, 3), math.log(N)))
    assert torch.allclose(u["std"], bins.std(unbiased=False).expand(1, 1, 2, 3))
    depths = disp_to_depth(bins, 0.1, 100.0)[1][0]
    assert torch.allclose(u["depth_std"], depths.std(unbiased=False).expand(1, 1, 2, 3), rtol=1e-5)  # metres, through the run's range
    assert torch.equal(u["post"], torch.zeros(1, 1, 2, 3))
    o = compute_sources(("entropy", "std", "depth_std"), _inputs(onehot, bins))
    assert o["entropy"].abs().max() < 1e-9 and o["std"].abs().max() < 1e-6 and o["depth_std"].abs().max() < 1e-4
    shared = compute_sources(("std",), UncertaintyInputs(None, uniform, bins[0]))  # (N,) bins shared by the batch
    assert torch.allclose(shared["std"], u["std"])


def test_choices_and_their_errors():
    assert resolve_sources("auto", True) == ("entropy", "std", "depth_std") and resolve_sources("auto", False) == ()
    assert resolve_sources("all", True) == ("entropy", "std", "depth_std", "post") and resolve_sources("all", False) == ("post",)
    assert resolve_sources("post, entropy,post", True) == ("post", "entropy") and resolve_sources("none", True) == ()
    with pytest.raises(ValueError, match="uncertainty=wobble: unknown source; choose from entropy, std, depth_std, post"):
        resolve_sources(["entropy", "wobble"], True)
    with pytest.raises(ValueError, match="uncertainty=entropy reads a probability volume, which the ContinuousHead does not have; its sources: post"):
        resolve_sources(["entropy", "post"], False, "the ContinuousHead")


def test_a_new_source_is_one_function():
    @uncertainty_source("ones_for_test")
    def _ones(x: UncertaintyInputs) -> torch.Tensor:
        return torch.ones_like(x.scaled)

    try:
        assert resolve_sources("ones_for_test", False) == ("ones_for_test",)
        assert compute_sources(("ones_for_test",), UncertaintyInputs(torch.zeros(1, 1, 2, 2)))["ones_for_test"].sum() == 4
    finally:
        SOURCES.pop("ones_for_test")


@pytest.mark.parametrize("sharpness, layout", [(1.0, "nchw"), (30.0, "nchw"), (300.0, "channels_last")])
def test_the_fused_moments_equal_the_two_pass_form_in_float64(sharpness, layout):
    """std and depth_std come from one matrix product per image (E[v²] − E[v]² in float64, rows
    centred, the volume normalised): equal to the direct two-pass form computed in float64, also for
    distributions sharp enough that float32 moments would cancel, and for the inference copy's
    channels-last volume."""
    g = torch.Generator().manual_seed(int(sharpness))
    B, N, H, W = 2, 16, 5, 7
    logits = torch.randn(B, H, W, N, generator=g) * sharpness
    prob = torch.softmax(logits, -1).permute(0, 3, 1, 2)
    if layout == "nchw":
        prob = prob.contiguous()
    bins = torch.sort(torch.rand(B, N, generator=g), 1)[0]
    u = compute_sources(("std", "depth_std"), _inputs(prob, bins))
    p64, b64 = prob.double(), bins.double()[:, :, None, None]
    p64 = p64 / p64.sum(1, keepdim=True)  # a float32 softmax sums to 1 to round-off only
    for name, values in (("std", b64), ("depth_std", disp_to_depth(b64, 0.1, 100.0)[1])):
        mean = (p64 * values).sum(1, keepdim=True)
        direct = (p64 * (values - mean) ** 2).sum(1, keepdim=True).sqrt()
        torch.testing.assert_close(u[name].double(), direct, rtol=2e-6, atol=1e-7)


def test_entropy_counts_zero_probabilities_as_zero():
    prob = torch.tensor([0.5, 0.5, 0.0, 0.0]).view(1, 4, 1, 1)
    u = compute_sources(("entropy",), _inputs(prob, torch.linspace(0, 1, 4)[None]))
    assert u["entropy"].item() == pytest.approx(math.log(2), abs=1e-7)
