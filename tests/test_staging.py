"""The staged training step (``accel.staging``, :mod:`depthbins.staging`): each scale's loss, a few
images at a time, differentiated as it is computed gives one backward's loss and gradients over the
whole step, frees each stage's graph, runs a head on one image's features, gives way to the whole
batch where it must, and leaves float16 features to the step's own backward."""

from __future__ import annotations

import pytest
import torch

from depthbins.geometry import DEFAULT_NORMALISED_K, scale_intrinsics
from depthbins.stack import build_model
from depthbins.staging import AUTO_IMAGES_PIXELS, images_per_stage, staged_value

B, H, W = 2, 64, 96


def _batch(dtype, stereo=False, seed=1, B=B):
    Ks, _ = scale_intrinsics(DEFAULT_NORMALISED_K, W, H, 4)
    K = [torch.from_numpy(k)[None].repeat(B, 1, 1).to(dtype) for k in Ks]
    g = torch.Generator().manual_seed(seed)
    frames = torch.rand(B, 4 if stereo else 3, 3, H, W, generator=g, dtype=dtype)
    target = [torch.nn.functional.interpolate(frames[:, 0], scale_factor=1 / 2**s, mode="area") if s else frames[:, 0] for s in range(4)]
    stereo_T = None
    if stereo:
        stereo_T = torch.eye(4, dtype=dtype).repeat(B, 1, 1)
        stereo_T[:, 0, 3] = 0.1
    return target, [frames[:, 1:]], K, frames[:, 0], frames[:, 1:], stereo_T


def _step(overrides, batch, monitors=False, distance=None):
    torch.manual_seed(0)
    model = build_model([*overrides, f"data.height={H}", f"data.width={W}"]).double()
    torch.manual_seed(1)  # the tie-breaking noise
    out = model(*batch[:5], monitors=monitors, stereo_T=batch[5], distance=distance)
    out.losses.loss.backward()
    return model, out, {n: p.grad for n, p in model.named_parameters() if p.grad is not None}


def _assert_same(got, want, loss, want_loss):
    assert got.keys() == want.keys() and len(want) > 100
    torch.testing.assert_close(loss, want_loss, rtol=1e-13, atol=0)
    for name, g in want.items():
        torch.testing.assert_close(got[name], g, rtol=1e-9, atol=1e-12 * float(g.abs().max()), msg=name)


HEADS = {
    "continuous": ["discretization=continuous"],
    "ud": ["discretization=ud", "bins=6"],
    "sid": ["discretization=sid", "bins=6"],
    "addv": ["discretization=addv", "bins=6"],
    "addv_ms_v1": ["discretization=addv", "bins=6", "supervision=ms", "loss.v1_multiscale=true", "data.source_scales=[0,1,2,3]"],
    "addv_mv": ["discretization=addv", "bins=6", "supervision=mv", "loss.velocity_weight=1.0"],  # the velocity term beside the staged loss
}


@pytest.mark.parametrize("staging", ["scales", "images"])
@pytest.mark.parametrize("head", list(HEADS))
def test_the_staged_step_has_the_loss_and_gradients_of_one_backward(head, staging):
    """float64, every parameter of both networks, the tie-breaking noise on: the same loss and
    gradients (to round-off: the poses' and features' gradients are summed in another order)."""
    stereo = "supervision=ms" in HEADS[head]
    target, sources, K, tgt_aug, src_aug, stereo_T = _batch(torch.float64, stereo)
    if "loss.v1_multiscale=true" in HEADS[head]:
        sources = [torch.nn.functional.interpolate(sources[0].flatten(0, 1), scale_factor=1 / 2**s, mode="area").unflatten(0, (B, -1))
                   if s else sources[0] for s in range(4)]
    batch = (target, sources, K, tgt_aug, src_aug, stereo_T)
    distance = torch.tensor([[0.9, 1.1]], dtype=torch.float64).repeat(B, 1) if "supervision=mv" in HEADS[head] else None
    _, out, grads = _step([*HEADS[head], "accel.staging=off"], batch, distance=distance)
    _, staged, staged_grads = _step([*HEADS[head], f"accel.staging={staging}"], batch, distance=distance)
    assert ("velocity" in out.losses.terms) == (distance is not None)
    _assert_same(staged_grads, grads, staged.losses.loss, out.losses.loss)
    for k, v in out.losses.terms.items():
        torch.testing.assert_close(staged.losses.terms[k], v.detach(), rtol=1e-6 if v.dtype == torch.float32 else 1e-11, atol=1e-15, msg=k)


def test_per_image_stages_run_each_head_on_one_image_and_the_outputs_are_the_batchs(monkeypatch):
    from depthbins.discretization.adaptive import AdaptiveBinsHead

    calls = []
    real = AdaptiveBinsHead.forward
    monkeypatch.setattr(AdaptiveBinsHead, "forward", lambda self, x: calls.append(x.shape[0]) or real(self, x))
    batch = _batch(torch.float64)
    _, whole, _ = _step(["discretization=addv", "bins=6", "accel.staging=off"], batch, monitors=True)
    calls.clear()
    _, staged, _ = _step(["discretization=addv", "bins=6", "accel.staging=images"], batch, monitors=True)
    assert calls == [1] * (4 * B)
    for s, o in staged.heads.items():
        assert o.prob is None and not o.disp.requires_grad
        torch.testing.assert_close(o.disp, whole.heads[s].disp.detach(), rtol=1e-12, atol=0)
        torch.testing.assert_close(o.bins, whole.heads[s].bins.detach(), rtol=1e-12, atol=0)
    assert staged.health.keys() == whole.health.keys() and "entropy" in staged.health  # the health, stage by stage
    for k, v in whole.health.items():
        assert staged.health[k] == pytest.approx(v, rel=1e-6, abs=1e-9), k


def test_auto_stages_hold_a_few_images_each_and_keep_the_maps_only_when_asked(monkeypatch):
    """``staging=auto`` splits a batch of 4 into equal stages of as many images as fit in
    ``AUTO_IMAGES_PIXELS`` (here 2; 6 bins count as 32): one backward's loss and gradients, and with
    ``loss.keep_maps`` the same masks and warped images as the unstaged step."""
    from depthbins import staging
    from depthbins.discretization.adaptive import AdaptiveBinsHead

    monkeypatch.setattr(staging, "AUTO_IMAGES_PIXELS", 2 * H * W + 5)
    calls = []
    real = AdaptiveBinsHead.forward
    monkeypatch.setattr(AdaptiveBinsHead, "forward", lambda self, x: calls.append(x.shape[0]) or real(self, x))
    batch = _batch(torch.float64, B=4)
    common = ["discretization=addv", "bins=6", "loss.keep_maps=true"]
    _, out, grads = _step([*common, "accel.staging=off"], batch)
    calls.clear()
    _, staged, staged_grads = _step([*common, "accel.staging=auto"], batch)
    assert calls == [2, 2] * 4
    _assert_same(staged_grads, grads, staged.losses.loss, out.losses.loss)
    assert staged.losses.maps.keys() == out.losses.maps.keys() == {f"{m}/{s}" for m in ("automask", "warped") for s in range(4)}
    for k, v in out.losses.maps.items():
        torch.testing.assert_close(staged.losses.maps[k], v.detach(), rtol=1e-12, atol=1e-12, msg=k)
    assert _step(["discretization=addv", "bins=6", "accel.staging=auto"], batch)[1].losses.maps == {}


def test_per_image_stages_give_way_to_the_whole_batch_where_an_image_keeps_no_pixel(monkeypatch):
    """L_u is averaged over the images that keep a pixel, a count no single stage knows: a scale where
    an image keeps none (its sources equal its target, no tie-breaking noise) runs again on the whole
    batch; the gradients are still one backward's."""
    target, sources, K, tgt_aug, src_aug, _ = _batch(torch.float64)
    sources = [sources[0].clone()]
    sources[0][0] = target[0][0, None]
    batch = (target, sources, K, tgt_aug, src_aug, None)
    common = ["discretization=addv", "bins=6", "loss.identity_noise=0"]
    _, out, grads = _step([*common, "accel.staging=off"], batch)
    assert float(out.losses.terms["automask_valid/0"]) < 0.5 + 1e-9  # image 0 keeps nothing
    from depthbins.discretization.adaptive import AdaptiveBinsHead

    calls = []
    real = AdaptiveBinsHead.forward
    monkeypatch.setattr(AdaptiveBinsHead, "forward", lambda self, x: calls.append(x.shape[0]) or real(self, x))
    _, staged, staged_grads = _step([*common, "accel.staging=images"], batch)
    assert calls == [1, B] * 4
    _assert_same(staged_grads, grads, staged.losses.loss, out.losses.loss)


def test_a_head_that_pools_the_batch_takes_it_whole():
    """``per_image = False`` (or a BatchNorm in training mode inside a head): that scale is staged on
    the whole batch, the others image by image, with one backward's gradients."""
    batch = _batch(torch.float64)
    _, out, grads = _step(["discretization=addv", "bins=6", "accel.staging=off"], batch)
    torch.manual_seed(0)
    model = build_model(["discretization=addv", "bins=6", "accel.staging=images", f"data.height={H}", f"data.width={W}"]).double()
    model.depth_net.decoder.head(1).per_image = False
    model.depth_net.decoder.head(2).bn = torch.nn.BatchNorm2d(3).double()  # a (here unused) BatchNorm
    assert not model.depth_net.decoder.head(2).runs_per_image() and model.depth_net.decoder.head(0).runs_per_image()
    torch.manual_seed(1)
    staged = model(*batch[:5])
    staged.losses.loss.backward()
    got = {n: p.grad for n, p in model.named_parameters() if p.grad is not None}
    _assert_same(got, grads, staged.losses.loss, out.losses.loss)


def _staged_nodes(loss) -> tuple[int, set[str]]:
    count, names, todo, seen = 0, set(), [loss.grad_fn], set()
    while todo:
        node = todo.pop()
        if node is None or node in seen:
            continue
        seen.add(node)
        names.add(type(node).__name__)
        if type(node).__name__ == "_StagedBackward":
            count += 1
            continue
        todo.extend(n for n, _ in node.next_functions)
    return count, names


def test_each_stages_graph_is_freed_and_float16_features_are_left_to_the_step():
    model = build_model(["discretization=continuous", "accel.staging=scales", f"data.height={H}", f"data.width={W}"])
    target, sources, K, tgt_aug, src_aug, _ = _batch(torch.float32)
    count, names = _staged_nodes(model(target, sources, K, tgt_aug, src_aug).losses.loss)
    assert count == 4 and not {"GridSampler2DBackward0", "SigmoidBackward0"} & names  # warping and the heads are behind the stages
    with torch.autocast("cpu", dtype=torch.float16):
        loss = model(target, sources, K, tgt_aug, src_aug).losses.loss
    assert _staged_nodes(loss)[0] == 0
    loss.backward()
    assert model.depth_net.decoder.head(0).conv.weight.grad is not None


def test_staged_value_passes_the_gradients_scaled_by_the_incoming_one_and_the_choices_are_checked():
    x = torch.randn(3, requires_grad=True)
    value = staged_value(torch.tensor(2.0), [x, torch.zeros(1)], [torch.ones(3), torch.ones(1)])
    (3.0 * value).backward()
    assert float(value) == 2.0 and torch.equal(x.grad, torch.full((3,), 3.0))
    P = AUTO_IMAGES_PIXELS
    cases = (("auto", P, 4), ("auto", 10, 4), ("auto", P // 5, 4, 128), ("auto", P // 3, 8), ("auto", P // 3, 8, 32), ("auto", P // 3, 8, 64),
             ("auto", P // 10, 12), ("auto", P // 10, 12, 128), ("images", 10, 4), ("scales", 10 ** 7, 4), ("off", 10 ** 7, 4))
    # a batch under P pixels is one stage; 8 images as 3 + 3 + 2 (N <= 32), as 1s for 64 bins; 12 as 6 + 6, as 2s for 128 bins
    assert [images_per_stage(*c) for c in cases] == [1, 4, 4, 3, 3, 1, 6, 2, 1, 4, 0]
    with pytest.raises(ValueError, match=r"accel.staging must be one of \('auto', 'images', 'scales', 'off'\), got 'sometimes'"):
        images_per_stage("sometimes", 1, 1)
