"""The staged backward (``loss.staged_backward``): each scale's loss differentiated as it is computed
gives the gradients of one backward over the whole step, frees that scale's graph, keeps the discrete
volumes instead of recomputing them, and refuses a graph it would cut wrongly."""

from __future__ import annotations

import pytest
import torch

from depthbins.discretization import volume as volume_module
from depthbins.geometry import DEFAULT_NORMALISED_K, scale_intrinsics
from depthbins.losses.staged import check_cut, stage
from depthbins.stack import build_model

B, H, W = 2, 64, 96


def _toy():
    g = torch.Generator().manual_seed(0)
    x = torch.randn(3, 4, generator=g, dtype=torch.float64, requires_grad=True)
    w = torch.randn(4, 2, generator=g, dtype=torch.float64, requires_grad=True)
    head = torch.randn(2, generator=g, dtype=torch.float64, requires_grad=True)
    return x, w, head


def test_stage_passes_the_gradients_of_the_cut_scaled_by_the_incoming_one():
    grads = {}
    for staged in (False, True):
        x, w, head = _toy()
        hidden = torch.tanh(x @ w)  # the "network"
        per_scale = [((hidden * head).sum() ** 2), (hidden.exp() * head).mean()]
        if staged:
            per_scale = [stage(loss, (hidden, head)) for loss in per_scale]
        total = (3.0 * per_scale[0] - 0.25 * per_scale[1]) / 2
        total.backward()
        grads[staged] = (total.detach(), x.grad, w.grad, head.grad)
    for plain, staged in zip(grads[False], grads[True]):
        torch.testing.assert_close(staged, plain, rtol=1e-12, atol=0)


def test_stage_refuses_a_graph_that_reaches_past_its_cut():
    x, w, head = _toy()
    hidden = torch.tanh(x @ w)
    loss = (hidden * head).sum() + (w**2).sum()  # w reaches the loss beside hidden
    with pytest.raises(RuntimeError, match=r"the loss at scale 2 reaches a parameter or leaf tensor of shape \(4, 2\).*staged_backward=false"):
        stage(loss, (hidden, head), where="the loss at scale 2")
    check_cut(loss, (hidden, head, w))  # with w in the cut the graph is fine


def test_stage_leaves_a_loss_without_gradient_alone_and_takes_only_scalars():
    x, w, head = _toy()
    with torch.no_grad():
        value = (x @ w).sum()
    assert stage(value, (x,)) is value
    with pytest.raises(ValueError, match="scalar"):
        stage(x @ w, (x,))


def _batch(dtype, stereo=False, seed=1):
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


HEADS = {
    "continuous": ["discretization=continuous"],
    "ud": ["discretization=ud", "bins=6"],
    "sid": ["discretization=sid", "bins=6"],
    "addv": ["discretization=addv", "bins=6"],
    "addv_ms_v1": ["discretization=addv", "bins=6", "supervision=ms", "loss.v1_multiscale=true", "data.source_scales=[0,1,2,3]"],
    "addv_recomputed": ["discretization=addv", "bins=6", "loss.keep_volumes=false"],
}


STAGINGS = {"scales": ["loss.stage_images=0"], "images": ["loss.stage_images=1"]}


@pytest.mark.parametrize("staging", list(STAGINGS))
@pytest.mark.parametrize("head", list(HEADS))
def test_the_staged_step_has_the_gradients_of_one_backward(head, staging, monkeypatch):
    """float64, every parameter of both networks: the same loss and the same gradients (to round-off:
    the poses' and features' gradients are summed over the scales in another order), staged per scale
    or per scale and image (the heads then run in the objective, one image at a time); the
    tie-breaking noise is on, drawn alike."""
    if "loss.keep_volumes=false" in HEADS[head]:  # every volume over CACHE_BYTES: recomputed, staged or not
        monkeypatch.setattr(volume_module, "CACHE_BYTES", 0)
    stereo = "supervision=ms" in HEADS[head]
    results = {}
    for staged in (False, True):
        torch.manual_seed(0)
        how = STAGINGS[staging] if staged else []
        model = build_model([*HEADS[head], *how, f"loss.staged_backward={str(staged).lower()}", f"data.height={H}", f"data.width={W}"]).double()
        assert model.objective.defers_heads(B * H * W) == (staged and staging == "images")
        target, sources, K, tgt_aug, src_aug, stereo_T = _batch(torch.float64, stereo)
        if "loss.v1_multiscale=true" in HEADS[head]:
            sources = [torch.nn.functional.interpolate(sources[0].flatten(0, 1), scale_factor=1 / 2**s, mode="area").unflatten(0, (B, -1))
                       if s else sources[0] for s in range(4)]
        torch.manual_seed(1)  # the tie-breaking noise
        out = model(target, sources, K, tgt_aug, src_aug, stereo_T=stereo_T)
        out.losses.loss.backward()
        results[staged] = (out.losses.loss.detach(), {n: p.grad for n, p in model.named_parameters() if p.grad is not None})
    (loss, grads), (staged_loss, staged_grads) = results[False], results[True]
    assert staged_grads.keys() == grads.keys() and len(grads) > 100
    torch.testing.assert_close(staged_loss, loss, rtol=1e-13, atol=0)
    for name, g in grads.items():
        torch.testing.assert_close(staged_grads[name], g, rtol=1e-9, atol=1e-12 * float(g.abs().max()), msg=name)


@pytest.mark.parametrize("stage_images", [0, 1])
def test_the_staged_step_keeps_every_volume_and_frees_it_before_the_step_backward(stage_images, monkeypatch):
    """With the volume under CACHE_BYTES nowhere, no chunk is ever recomputed: the logits convolution
    runs once per chunk (the forward; one chunk per head call at this size: per stage of images),
    and each scale's volume is released by its own stage."""
    monkeypatch.setattr(volume_module, "CACHE_BYTES", 0)
    calls = []
    real = volume_module.Volume.chunk_logits
    monkeypatch.setattr(volume_module.Volume, "chunk_logits", lambda self, sl: calls.append(sl) or real(self, sl))
    volumes = []
    real_head = volume_module.volume_head
    monkeypatch.setattr("depthbins.discretization.base.volume_head", lambda *a, **k: (lambda r: volumes.append(r[1]) or r)(real_head(*a, **k)))
    model = build_model(["discretization=addv", "bins=6", "loss.staged_backward=true", f"loss.stage_images={stage_images}",
                         f"data.height={H}", f"data.width={W}"])
    target, sources, K, tgt_aug, src_aug, _ = _batch(torch.float32)
    out = model(target, sources, K, tgt_aug, src_aug)
    forward_calls = len(calls)
    assert forward_calls == len(volumes) == 4 * (B if stage_images else 1)
    assert all(v.cache is None and not v.pending for v in volumes)  # read by their stage's backward
    out.losses.loss.backward()
    assert len(calls) == forward_calls  # the step's backward recomputed nothing
    assert all(p.grad is not None for n, p in model.depth_net.named_parameters() if ".fc." not in n)  # (torchvision's unused classifier)


@pytest.mark.parametrize("staged, held", [(False, True), (True, False)], ids=["one_backward_holds", "staged_does_not"])
def test_a_volume_that_is_not_kept_is_held_for_its_occupancy_only_without_staging(staged, held, monkeypatch):
    """``loss.keep_volumes=false``: staged, a volume over CACHE_BYTES is not held for the occupancy
    (the scale's loss is the step's peak); with one backward it is (HOLD_FOR_OCCUPANCY)."""
    monkeypatch.setattr(volume_module, "CACHE_BYTES", 0)
    seen = []
    real = volume_module._WeightedSum.forward
    monkeypatch.setattr(volume_module._WeightedSum, "forward", staticmethod(lambda ctx, t, w, v: seen.append((v.held, v.cache is not None)) or real(ctx, t, w, v)))
    model = build_model(["discretization=addv", "bins=6", f"loss.staged_backward={str(staged).lower()}", "loss.keep_volumes=false", "loss.stage_images=0",
                         f"data.height={H}", f"data.width={W}"])
    target, sources, K, tgt_aug, src_aug, _ = _batch(torch.float32)
    model(target, sources, K, tgt_aug, src_aug).losses.loss.backward()
    assert seen == [(held, held)] * 4


def test_the_staged_step_frees_each_scales_loss_graph():
    """After the forward, nothing of a scale's loss graph is reachable from the step's loss but the
    staged node: its inputs are the heads' features and parameters and the poses."""
    model = build_model(["discretization=continuous", "loss.staged_backward=true", f"data.height={H}", f"data.width={W}"])
    target, sources, K, tgt_aug, src_aug, _ = _batch(torch.float32)
    out = model(target, sources, K, tgt_aug, src_aug)
    names = set()
    todo = [out.losses.loss.grad_fn]
    while todo:
        node = todo.pop()
        if node is None:
            continue
        names.add(type(node).__name__)
        if type(node).__name__ != "_StagedBackward":
            todo.extend(n for n, _ in node.next_functions)
    assert "_StagedBackward" in names
    assert not {"GridSampler2DBackward0", "SigmoidBackward0"} & names  # warping and the heads are behind the stages


def _staged_nodes(loss) -> int:
    count, todo, seen = 0, [loss.grad_fn], set()
    while todo:
        node = todo.pop()
        if node is None or node in seen:
            continue
        seen.add(node)
        count += type(node).__name__ == "_StagedBackward"
        todo.extend(n for n, _ in node.next_functions)
    return count


def test_float16_features_are_not_staged():
    """Under float16 autocast (``16-mixed``) the gradient scaler's factor reaches only the step's own
    backward, so the objective leaves those scales unstaged; float32 features are staged."""
    model = build_model(["discretization=continuous", "loss.staged_backward=true", f"data.height={H}", f"data.width={W}"])
    target, sources, K, tgt_aug, src_aug, _ = _batch(torch.float32)
    assert _staged_nodes(model(target, sources, K, tgt_aug, src_aug).losses.loss) == 4
    with torch.autocast("cpu", dtype=torch.float16):
        heads = model.depth_net(tgt_aug.contiguous(memory_format=torch.channels_last))
        assert heads[0].cut[0].dtype == torch.float16
        T = model.poses(tgt_aug, src_aug)
        loss = model.objective(heads, target, sources, T, K).loss
    assert _staged_nodes(loss) == 0
    loss.backward()
    assert model.depth_net.decoder.head(0).conv.weight.grad is not None


def _step_grads(overrides, batch):
    torch.manual_seed(0)
    model = build_model([*overrides, f"data.height={H}", f"data.width={W}"]).double()
    torch.manual_seed(1)
    out = model(*batch[:5])
    out.losses.loss.backward()
    return model, out, {n: p.grad for n, p in model.named_parameters() if p.grad is not None}


def test_per_image_stages_give_way_to_the_whole_batch_where_an_image_keeps_no_pixel(monkeypatch):
    """L_u is averaged over the images that have a pixel auto-masking keeps, a count no single stage
    knows: a scale where an image keeps none is staged as a whole (its sources equal its target, and
    without tie-breaking noise the identity error wins everywhere) — the gradients are still one
    backward's, and the head runs once more there, on the whole batch."""
    target, sources, K, tgt_aug, src_aug, _ = _batch(torch.float64)
    sources = [sources[0].clone()]
    sources[0][0] = target[0][0, None]  # image 0: both sources are its target
    batch = (target, sources, K, tgt_aug, src_aug)
    common = ["discretization=addv", "bins=6", "loss.identity_noise=0"]
    _, out, grads = _step_grads([*common, "loss.staged_backward=false"], batch)
    assert float(out.losses.terms["automask_valid/0"]) < 0.5 + 1e-9  # image 0 keeps nothing
    calls = []
    from depthbins.discretization.adaptive import AdaptiveBinsHead

    real = AdaptiveBinsHead.forward
    monkeypatch.setattr(AdaptiveBinsHead, "forward", lambda self, x: calls.append(x.shape[0]) or real(self, x))
    _, staged_out, staged_grads = _step_grads([*common, "loss.staged_backward=true", "loss.stage_images=1"], batch)
    assert calls == [1, B] * 4  # every scale: image 0's stage finds no kept pixel, then the whole batch
    torch.testing.assert_close(staged_out.losses.loss, out.losses.loss, rtol=1e-13, atol=0)
    for name, g in grads.items():
        torch.testing.assert_close(staged_grads[name], g, rtol=1e-9, atol=1e-12 * float(g.abs().max()), msg=name)


def test_per_image_stages_keep_one_images_volume_and_fill_in_the_outputs(monkeypatch):
    """Deferred heads run one image at a time: no volume of more than one image exists, the step's
    outputs carry the batch's detached disparity and bins, and the terms equal the whole batch's."""
    shapes = []
    real = volume_module.volume_head
    monkeypatch.setattr("depthbins.discretization.base.volume_head", lambda x, *a, **k: shapes.append(x.shape[0]) or real(x, *a, **k))
    target, sources, K, tgt_aug, src_aug, _ = _batch(torch.float64)
    results = {}
    for si in (0, 1):
        shapes.clear()
        model, out, _ = _step_grads(["discretization=addv", "bins=6", "loss.staged_backward=true", f"loss.stage_images={si}", "loss.keep_maps=true"],
                                    (target, sources, K, tgt_aug, src_aug))
        results[si] = (out, list(shapes))
    (whole, whole_shapes), (per_image, per_image_shapes) = results[0], results[1]
    assert whole_shapes == [B] * 4 and per_image_shapes == [1] * (4 * B)
    for s, o in per_image.heads.items():
        assert o.deferred and o.disp.shape == whole.heads[s].disp.shape and not o.disp.requires_grad
        torch.testing.assert_close(o.disp, whole.heads[s].disp.detach(), rtol=1e-12, atol=0)
        torch.testing.assert_close(o.bins, whole.heads[s].bins.detach(), rtol=1e-12, atol=0)
    assert per_image.losses.terms.keys() == whole.losses.terms.keys()
    for k, v in whole.losses.terms.items():
        tol = 1e-6 if v.dtype == torch.float32 else 1e-11  # (automask_valid: a float32 share)
        torch.testing.assert_close(per_image.losses.terms[k], v, rtol=tol, atol=1e-15, msg=k)
    for k, v in whole.losses.maps.items():
        assert torch.equal(per_image.losses.maps[k], v) if v.dtype == torch.bool else torch.allclose(per_image.losses.maps[k], v), k


BIG, SMALL = 8 * 128 * 416, 4 * 64 * 192  # pixels a batch: the paper's scale, the main job's


@pytest.mark.parametrize("overrides, pixels, defers", [
    (["loss.uniformizing_scope=batch", "loss.stage_images=1"], BIG, False), (["loss.staged_backward=false"], BIG, False),
    (["loss.stage_images=0"], BIG, False), (["loss.stage_images=1"], SMALL, True), ([], BIG, True), ([], SMALL, False),
], ids=["batch_scope", "unstaged", "zero", "one", "auto_big", "auto_small"])
def test_which_objectives_defer_the_heads(overrides, pixels, defers):
    """``loss.stage_images``: a count, or ``auto`` (the config's default): per image from
    ``AUTO_STAGE_PIXELS`` pixels a batch; never for L_u over the batch or without staging."""
    model = build_model(["discretization=addv", "bins=6", *overrides, f"data.height={H}", f"data.width={W}"])
    assert model.objective.defers_heads(pixels) == defers


def test_stage_images_must_be_a_count():
    from depthbins.losses import SelfSupervisedObjective

    for bad in (-1, 1.5, True, "sometimes"):
        with pytest.raises(ValueError, match=r"loss.stage_images must be an integer >= 0 .* or 'auto'"):
            SelfSupervisedObjective(stage_images=bad)
    assert SelfSupervisedObjective(stage_images="auto").images_per_stage(2**17) == 1


def test_a_head_that_pools_the_batch_is_run_by_the_decoder():
    """``per_image = False`` (or BatchNorm in training mode inside a head): the decoder runs that head
    on the whole batch even when the objective stages per image; the other scales stay deferred,
    and the step's gradients are still one backward's."""
    target, sources, K, tgt_aug, src_aug, _ = _batch(torch.float64)
    batch = (target, sources, K, tgt_aug, src_aug)
    _, _, grads = _step_grads(["discretization=addv", "bins=6", "loss.staged_backward=false"], batch)
    torch.manual_seed(0)
    model = build_model(["discretization=addv", "bins=6", "loss.stage_images=1", f"data.height={H}", f"data.width={W}"]).double()
    model.depth_net.decoder.head(1).per_image = False
    model.depth_net.decoder.head(2).bn = torch.nn.BatchNorm2d(3).double()  # a (here unused) BatchNorm
    assert not model.depth_net.decoder.head(2).runs_per_image() and model.depth_net.decoder.head(0).runs_per_image()
    torch.manual_seed(1)
    out = model(*batch)
    assert [out.heads[s].deferred for s in range(4)] == [True, False, False, True]
    out.losses.loss.backward()
    for name, p in model.named_parameters():
        if name in grads:
            torch.testing.assert_close(p.grad, grads[name], rtol=1e-9, atol=1e-12 * float(grads[name].abs().max()), msg=name)
