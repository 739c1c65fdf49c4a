"""Each scale's loss differentiated as soon as it exists (``loss.staged_backward``), the rest of the
graph later.

Scale s's loss ``L_s`` (photometric, smoothness and uniformizing terms at that scale) reaches the rest
of the step's graph only through a few tensors: the head's input features ``X_s``, the head's own
parameters and the poses ``T``. Its backward down to them needs nothing from the other scales, so it
can run right after ``L_s`` is computed: ``∂L_s/∂X_s``, ``∂L_s/∂θ_head`` and ``∂L_s/∂T`` are kept (a
few MB) and ``L_s``'s graph — its warped images, its SSIM maps, the head's probability volume — is
freed then, instead of waiting for the step's backward. The step's loss is then a node
(:func:`stage`) whose backward hands those gradients, times its own incoming gradient, to the
networks' backward.

The arithmetic is the same as one backward over the whole graph: the same operations on the same
values, the gradients of ``X_s`` and ``T`` summed over the scales in another order (float round-off;
``tests/test_staged.py`` compares both ways in float64 for every head). Two things change:

- **memory**: at most one scale's loss graph is alive at a time (4 at the end of the forward
  without staging);
- **the discrete heads' volume** is kept from its forward to its backward at every scale, because
  that backward now runs within the same scale's loss instead of after the whole forward: nothing is
  recomputed (``loss.keep_volumes``; with it off, :data:`~depthbins.discretization.volume.CACHE_BYTES`
  decides as without staging, without the hold for the occupancy).

**Per image** (``loss.stage_images``; ``auto``, the config's default, from
:data:`~depthbins.losses.objective.AUTO_STAGE_PIXELS` pixels a batch): every term of a scale's loss is a mean over
equally many pixels per image, or over images, so the loss of a batch is the mean of its images'
losses, and each image's loss can be staged on its own. The depth net then leaves its heads to the
objective (``DepthNet(defer=True)``, ``HeadOutput.head``), which runs a head on one image's
features, computes that image's loss, differentiates it down to those features, the head's
parameters and that image's poses, and frees its graph before the next image
(:meth:`~depthbins.losses.objective.SelfSupervisedObjective._per_image`); :func:`staged_value`
hands the batch's summed gradients to the step's backward. So one image's volume (ADDV-128 at scale
0 of 416×128: 27 instead of 218 MB) and one image's loss graph are alive at a time. The tie-breaking
noise is drawn for the whole batch and sliced, so the random stream is that of one whole-batch
stage. Two cases take the whole batch in one stage instead: ``uniformizing_scope="batch"`` (its L_u
pools the batch), and a scale where some image has no pixel that auto-masking keeps (L_u is averaged
over the images that have one, a count no single image knows; the head then runs once more, on the
whole batch). A head that pools the batch itself (``per_image = False``, or BatchNorm in training
mode) is run by the decoder as before.

:func:`stage` checks, before it differentiates, that every path from ``L_s`` back to a tensor that
needs a gradient goes through the tensors it was given; a head that read anything else (a custom head
sharing a module with another scale's head through something other than its parameters, say) gets
a ``RuntimeError`` naming the leaf's shape, instead of gradients that silently miss a part. The objective
does not stage a scale whose features are float16 (``16-mixed``): the gradient scaler's factor, which
keeps float16 gradients from underflowing, is applied by the step's backward only.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import Tensor


def check_cut(loss: Tensor, cut: Sequence[Tensor], where: str = "the loss") -> None:
    """``RuntimeError`` unless every path from ``loss``'s graph to a tensor requiring a gradient passes
    through one of ``cut`` (non-leaf tensors: their ``grad_fn``; leaves: themselves)."""
    stops = {t.grad_fn for t in cut if t.grad_fn is not None}
    leaves = {id(t) for t in cut if t.grad_fn is None}
    seen: set = set()
    todo = [loss.grad_fn]
    while todo:
        node = todo.pop()
        if node is None or node in seen or node in stops:
            continue
        seen.add(node)
        variable = getattr(node, "variable", None)  # AccumulateGrad: a leaf that wants a gradient
        if variable is not None and id(variable) not in leaves:
            shape = tuple(variable.shape)
            raise RuntimeError(f"loss.staged_backward: {where} reaches a parameter or leaf tensor of shape {shape} that is not its "
                               "head's (nor the head's input features or the poses); staging would drop its gradient. "
                               "Set loss.staged_backward=false for this head.")
        todo.extend(next_node for next_node, _ in node.next_functions)


class _Staged(torch.autograd.Function):
    """``(value, *cut, *grads) → value``; its backward returns ``grads`` × the incoming gradient for ``cut``."""

    @staticmethod
    def forward(ctx, value: Tensor, count: int, *tensors: Tensor):
        ctx.grads = tensors[count:]
        return value.clone()

    @staticmethod
    def backward(ctx, g_out: Tensor):
        grads, ctx.grads = ctx.grads, ()
        scaled = [None if g is None else g * g_out.to(g.dtype) for g in grads]
        return (None, None, *scaled, *([None] * len(scaled)))


def stage(loss: Tensor, cut: Sequence[Tensor], where: str = "the loss", check: bool = True) -> Tensor:
    """``loss`` (a scalar) with its graph differentiated now down to ``cut`` and freed: a tensor of the
    same value whose backward passes ``∂loss/∂cut`` × its incoming gradient to ``cut`` (module
    docstring). Tensors of ``cut`` that need no gradient are dropped; ``check`` runs :func:`check_cut`."""
    if loss.dim() != 0:
        raise ValueError(f"stage takes a scalar loss, got shape {tuple(loss.shape)}")
    cut = [t for t in dict.fromkeys(cut, None) if t.requires_grad]
    if not loss.requires_grad or not cut:
        return loss
    if check:
        check_cut(loss, cut, where)
    grads = torch.autograd.grad(loss, cut, allow_unused=True)
    return _Staged.apply(loss.detach(), len(cut), *cut, *grads)


def staged_value(value: Tensor, cut: Sequence[Tensor], grads: Sequence[Tensor | None]) -> Tensor:
    """A scalar of ``value``'s value whose backward passes ``grads`` (already computed, e.g. summed
    over the objective's per-image stages), times its incoming gradient, to ``cut``; the tensors of
    ``cut`` that need no gradient are dropped with theirs."""
    pairs = [(t, g) for t, g in zip(cut, grads, strict=True) if t.requires_grad]
    if not pairs:
        return value.detach()
    return _Staged.apply(value.detach(), len(pairs), *(t for t, _ in pairs), *(g for _, g in pairs))
