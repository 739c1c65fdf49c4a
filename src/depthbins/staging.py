"""The training step in stages (``accel.staging``): each scale's loss, one image (or the whole
batch) at a time, differentiated as soon as it exists, its graph freed then.

Scale s's loss ``L_s`` reaches the rest of the step's graph only through the head's input features
``X_s``, the head's parameters and the poses ``T``. So the step can run each head itself, on a few
images' features at a time (detached copies, leaves of their own), compute those images' loss at
that scale (:meth:`~depthbins.losses.objective.SelfSupervisedObjective.scale_loss`), take its
gradients down to the leaves with ``torch.autograd.grad`` and free its graph — the volume, the
warped images, the SSIM maps — before the next stage. The step's loss is then a node
(``_Staged``) whose backward hands the summed gradients, times its incoming gradient, to
``X_s``, the heads' parameters and ``T``: the networks' backward runs from there as without
staging. Every term of a scale's loss is a mean over equally many pixels per image (or over images),
so the batch's loss is its images' losses weighted by their share; values and gradients equal one
backward over the whole step to float round-off (``tests/test_staging.py``, float64, every head).

``images``: one image a stage; ``scales``: the whole batch a stage (one scale's graph alive at a
time); ``auto`` (the default): a batch of fewer than :data:`AUTO_IMAGES_PIXELS` pixels at the loss
resolution is one stage, a larger one is split into equal stages of at most that many pixels for a
head of up to :data:`AUTO_STAGE_BINS` bins (the photometric loss's own maps hold about as many floats
a pixel), proportionally fewer for more bins, at least one image; ``off``: one backward over the
whole step. A scale takes the whole batch in one stage where its loss pools the batch
(``loss.uniformizing_scope=batch``), where a head's output for one image depends on the others'
(:meth:`~depthbins.discretization.base.DiscretizationHead.runs_per_image`), and where some image
keeps no pixel under auto-masking (L_u is averaged over the images that keep one, a count no single
image knows: that scale is run again on the whole batch). Float16 features (``16-mixed``) are not
staged: the gradient scaler scales the step's own backward only.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import Tensor

from depthbins.discretization.base import HeadOutput
from depthbins.losses.objective import ScaleLoss
from depthbins.metrics.health import disparity_health, volume_health, volume_sums

STAGINGS = ("auto", "images", "scales", "off")
#: ``staging=auto`` stages a batch of this many pixels (B·H·W at the loss resolution), in stages of at
#: most this many pixels × :data:`AUTO_STAGE_BINS` / the head's bins (module docstring).
AUTO_IMAGES_PIXELS = 2**17
#: The bins up to which a stage of ``staging=auto`` holds :data:`AUTO_IMAGES_PIXELS` pixels: the
#: photometric loss's own maps hold about as many floats a pixel as a volume of this many bins.
AUTO_STAGE_BINS = 32


class _Staged(torch.autograd.Function):
    """``(value, count, *cut, *grads) → value``; its backward returns ``grads`` × the incoming gradient for ``cut``."""

    @staticmethod
    def forward(ctx, value: Tensor, count: int, *tensors: Tensor):
        ctx.grads = tensors[count:]
        return value.clone()

    @staticmethod
    def backward(ctx, g_out: Tensor):
        grads, ctx.grads = ctx.grads, ()
        return (None, None, *[None if g is None else g * g_out.to(g.dtype) for g in grads], *([None] * len(grads)))


def staged_value(value: Tensor, cut: Sequence[Tensor], grads: Sequence[Tensor | None]) -> Tensor:
    """A scalar of ``value``'s value whose backward passes ``grads``, times its incoming gradient,
    to ``cut`` (the tensors of ``cut`` that need no gradient are dropped with theirs)."""
    pairs = [(t, g) for t, g in zip(cut, grads, strict=True) if t.requires_grad and g is not None]
    if not pairs:
        return value.detach()
    return _Staged.apply(value.detach(), len(pairs), *(t for t, _ in pairs), *(g for _, g in pairs))


def images_per_stage(staging: str, pixels: int, batch: int, bins: int | None = None) -> int:
    """Images a stage holds for ``batch`` images of ``pixels`` pixels each and a head of ``bins`` bins
    (``None``: continuous); 0 = not staged."""
    if staging not in STAGINGS:
        raise ValueError(f"accel.staging must be one of {STAGINGS}, got {staging!r}")
    if staging == "off":
        return 0
    if staging == "images":
        fit = 1
    elif staging == "scales" or batch * pixels < AUTO_IMAGES_PIXELS:
        fit = batch
    else:
        fit = max(1, AUTO_IMAGES_PIXELS * AUTO_STAGE_BINS // (pixels * max(bins or 0, AUTO_STAGE_BINS)))
    return -(-batch // -(-batch // fit))  # the batch in equal stages of at most `fit` images


def _scale(head, x: Tensor, inputs, objective, alpha3: float, monitors: bool, per_stage: int):
    """One scale in stages of ``per_stage`` images: ``(ScaleLoss with a staged loss, disp, bins,
    volume sums)``, or ``None`` when some image keeps no pixel under auto-masking (module docstring)."""
    B = x.shape[0]
    params = [p for p in head.parameters() if p.requires_grad]
    grads_x, grads_T = torch.zeros_like(x), torch.zeros_like(inputs.T) if inputs.T.requires_grad else None
    grads_p: list[Tensor | None] = [None] * len(params)  # None for a parameter the loss does not reach, as in one backward
    parts, disp, bins, sums = [], [], [], []
    for start in range(0, B, per_stage):
        sl = slice(start, min(B, start + per_stage))
        share = (sl.stop - sl.start) / B
        x_b = x[sl].detach().requires_grad_(True)
        T_b = inputs.T[sl].detach().requires_grad_(inputs.T.requires_grad)
        out = head(x_b)
        result = objective.scale_loss(out, inputs.images(sl, T_b), alpha3, monitors)
        if per_stage < B and result.uniform is not None and not bool((result.valid.flatten(1).any(1)).all()):
            return None
        leaves = [x_b, *params] + ([T_b] if T_b.requires_grad else [])
        got = torch.autograd.grad(result.loss * share, leaves, allow_unused=True)
        if got[0] is not None:
            grads_x[sl] = got[0]
        for k, g in enumerate(got[1 : 1 + len(params)]):
            if g is not None:
                grads_p[k] = g if grads_p[k] is None else grads_p[k] + g
        if T_b.requires_grad and got[-1] is not None:
            grads_T[sl] = got[-1]
        result.warped = result.warped.detach() if objective.keep_maps else None  # only the logged maps need it
        parts.append((share, result))
        disp.append(out.disp.detach())
        if out.bins is not None:
            bins.append(out.bins.detach())
        if monitors and out.prob is not None:
            sums.append(volume_sums(out.prob))
    combined = _combine(parts)
    cut, grads = [x, *params, inputs.T], [grads_x, *grads_p, grads_T]
    combined.loss = staged_value(combined.loss, cut, grads)
    return combined, torch.cat(disp), (torch.cat(bins) if bins else None), sums


def _combine(parts: Sequence[tuple[float, ScaleLoss]]) -> ScaleLoss:
    """The batch's :class:`ScaleLoss` from its stages' ``(share of the images, result)``: means
    weighted by the shares, masks and (where kept) warped images concatenated (all detached)."""

    def mean(name: str):
        values = [getattr(r, name) for _, r in parts]
        return None if values[0] is None else sum(share * v.detach() for (share, _), v in zip(parts, values))

    return ScaleLoss(loss=mean("loss"), photometric_part=mean("photometric_part"), photometric=mean("photometric"), smooth=mean("smooth"),
                     valid=torch.cat([r.valid for _, r in parts]), warped=None if parts[0][1].warped is None else torch.cat([r.warped for _, r in parts]),
                     grid_nonfinite=torch.stack([r.grid_nonfinite for _, r in parts]).any(), valid_share=mean("valid_share"),
                     uniform=mean("uniform"), uniform_argmax=mean("uniform_argmax"))


def staged_step(model, target: Sequence[Tensor], sources: Sequence[Tensor], K: Sequence[Tensor], target_aug: Tensor, sources_aug: Tensor,
                monitors: bool = False, step: int | None = None, stereo_T: Tensor | None = None):
    """:meth:`DepthPoseModel.forward <depthbins.model.DepthPoseModel.forward>` in stages (module
    docstring): the same :class:`~depthbins.model.StepOutput`, its heads' outputs detached (``prob``
    not kept) and, at monitor steps, the health of the finest scale's head computed stage by stage."""
    from depthbins.model import StepOutput

    objective, depth_net = model.objective, model.depth_net
    features = depth_net.head_inputs(target_aug)
    T = model.poses(target_aug, sources_aug, stereo_T)
    scales = sorted(features)
    inputs = objective.scale_inputs(scales, target, sources, T, K)
    alpha3 = objective.alpha3(step)
    B = target[0].shape[0]
    results, heads, health = {}, {}, None
    for s in scales:
        head, x = depth_net.decoder.head(s), features[s]
        if x.dtype == torch.float16:  # left to the step's backward (module docstring)
            out = head(x)
            results[s], heads[s] = objective.scale_loss(out, inputs[s], alpha3, monitors), out
            continue
        per_stage = B
        if head.runs_per_image() and objective.uniformizing_scope == "image":
            per_stage = images_per_stage(model.staging, target[0].shape[-2] * target[0].shape[-1], B, head.num_bins)
        staged = _scale(head, x, inputs[s], objective, alpha3, monitors, per_stage) if per_stage < B else None
        if staged is None:
            staged = _scale(head, x, inputs[s], objective, alpha3, monitors, B)
        results[s], disp, bins, volumes = staged
        heads[s] = HeadOutput(disp=disp, bins=bins)
        if monitors and s == scales[0]:
            health = {**disparity_health(disp), **(volume_health(bins=bins, sums=volumes) if volumes else {})}
    return StepOutput(losses=objective.combine(results, alpha3), heads=heads, T=T, health=health)
