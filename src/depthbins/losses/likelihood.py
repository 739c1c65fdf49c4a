"""Trainable uncertainty: the Laplacian log-likelihoods of Poggi et al. (CVPR 2020, "On the
uncertainty of self-supervised monocular depth estimation"), for every head.

- **Log** (``trained_uncertainty=log``): the decoder predicts a per-pixel scale ``σ`` at every scale
  (``model.depth_net.sigma``) and the photometric error enters as a Laplacian negative
  log-likelihood, ``pe/σ + log σ`` on the per-pixel minimum reprojection error after auto-masking
  (:func:`laplacian_nll`; ``loss.log_likelihood=true`` in :class:`~depthbins.losses.objective.SelfSupervisedObjective`).
  With ``σ ≡ 1`` it is the plain loss. The evaluation source ``log`` is that σ.
- **Self-Teaching** (``trained_uncertainty=self``, :class:`SelfTeachingObjective`): a student is trained on a
  teacher checkpoint's disparities with ``|d_s − d_t|/σ + log σ`` and no photometric term. The
  evaluation source ``self`` is the student's σ, in normalised disparity.

Poggi et al. leave open at which scales the student is taught; here each of the student's scales
learns the teacher's same scale, both upsampled to the input size as the photometric loss upsamples
disparities, and the scales are averaged (``teach_scales=each``; a student equal to its teacher then
has zero loss at every scale); ``teach_scales=finest`` teaches scale 0 only.
The discrete heads keep their uniformizing term on every pixel (``loss.uniformizing_weight``; 0
drops it), the head's own regulariser rather than a photometric term.
"""

from __future__ import annotations

from collections.abc import Mapping

import torch
import torch.nn.functional as F
from torch import Tensor

from depthbins.discretization.base import HeadOutput
from depthbins.losses.objective import LossOutput, SelfSupervisedObjective
from depthbins.losses.uniformizing import uniformizing_loss
from depthbins.precision import float32_region


def laplacian_nll(error: Tensor, sigma: Tensor) -> Tensor:
    """``error / σ + log σ`` per pixel: the negative log-likelihood of a Laplacian of scale ``σ``
    (up to ``log 2``) for a non-negative ``error``; shapes broadcast (``(B, 1, H, W)``)."""
    return error / sigma + torch.log(sigma)


def upsampled(x: Tensor, size: tuple[int, int]) -> Tensor:
    """``(B, C, h, w)`` → ``(B, C, *size)``, bilinear as the objective upsamples disparities."""
    return x if tuple(x.shape[-2:]) == tuple(size) else F.interpolate(x, list(size), mode="bilinear", align_corners=False)


#: ``loss.teach_scales``: which of the student's scales the teacher's disparity teaches.
TEACH_SCALES = ("each", "finest")


class SelfTeachingObjective(SelfSupervisedObjective):
    """Self-Teaching (module docstring): ``mean_s mean_px |up(d_s) − up(t_s)| / up(σ_s) + log up(σ_s)``
    plus ``α₃ L_u`` for a discrete head, with ``t_s`` the teacher's normalised disparity at scale s
    of the image the student sees and ``up`` the bilinear upsampling to the input size.

    Args:
        teacher: a ``depthbins-train`` checkpoint, loaded through the trusted-checkpoint path
            (:func:`depthbins.stack.load_module`; a pickle or a foreign ``_target_`` is refused). Its
            head may differ from the student's; its resolution and depth range must not.
        teach_scales: ``all`` | ``finest`` (module docstring).
        **kwargs: :class:`~depthbins.losses.objective.SelfSupervisedObjective`'s (α₃ and the uniformizing keys
            are read; the photometric ones are kept for validation's photometric monitor only).

    The teacher is read by :func:`depthbins.stack.load_teacher` (``depthbins-train`` calls it before
    the first step, with the run's resolution) and is never part of the state dict: a student's
    checkpoint evaluates without the teacher's file.
    """

    def __init__(self, teacher: str | None = None, teach_scales: str = "each", **kwargs):
        super().__init__(**kwargs)
        if not teacher:
            raise ValueError("trained_uncertainty=self trains a student on a teacher's disparities: give loss.teacher=<a depthbins-train checkpoint>")
        if teach_scales not in TEACH_SCALES:
            raise ValueError(f"loss.teach_scales must be one of {TEACH_SCALES}, got {teach_scales!r}")
        self.teacher_path = str(teacher)
        self.teach_scales = teach_scales
        self._teacher_state: dict = {}  # not a submodule: not in the state dict, not moved by .to()

    def set_teacher(self, net, trained_at: tuple[int, int], student_range=None, height: int | None = None, width: int | None = None) -> None:
        """Take the teacher's frozen depth net, trained at ``trained_at = (height, width)``
        (:func:`depthbins.stack.load_teacher` reads it from ``teacher_path``), after checking it
        against the student: the same depth range as ``student_range`` and, given, the resolution
        ``height × width``; ``ConfigError`` naming ``loss.teacher`` otherwise."""
        from depthbins.config import ConfigError

        size = (int(trained_at[0]), int(trained_at[1]))
        if height is not None and width is not None and (int(height), int(width)) != size:
            raise ConfigError(f"loss.teacher={self.teacher_path!r} was trained at {size[0]}x{size[1]}, the student at {height}x{width}: "
                              "a teacher teaches at its own resolution; train the student at it (data.height/data.width)")
        teacher_range = net.depth_range
        if student_range is not None and (teacher_range.min_depth, teacher_range.max_depth) != (student_range.min_depth, student_range.max_depth):
            raise ConfigError(f"loss.teacher={self.teacher_path!r} has the depth range {teacher_range.min_depth:g}-{teacher_range.max_depth:g} m, "
                              f"the student {student_range.min_depth:g}-{student_range.max_depth:g} m: their normalised disparities would "
                              "mean different depths; set min_depth/max_depth to the teacher's")
        self._teacher_state.update(net=net.eval(), size=size)

    @torch.no_grad()
    def teacher_disparity(self, image: Tensor, scales=None) -> dict[int, Tensor]:
        """The teacher's normalised disparity ``{scale: (B, 1, H/2^s, W/2^s)}`` of ``image (B, 3, H, W)``
        at ``scales`` (default: those ``teach_scales`` reads of the teacher's)."""
        if "net" not in self._teacher_state:
            raise RuntimeError(f"the teacher {self.teacher_path!r} is not loaded: depthbins.stack.load_teacher(objective, …) reads it "
                               "(depthbins-train does so before the first step)")
        net, size = self._teacher_state["net"], self._teacher_state["size"]
        if tuple(image.shape[-2:]) != size:
            raise ValueError(f"loss.teacher={self.teacher_path!r} was trained at {size[0]}x{size[1]}, the student sees {image.shape[-2]}x{image.shape[-1]}")
        first = next(net.parameters())
        if first.device != image.device:
            net.to(image.device)
        if scales is None:
            scales = net.scales if self.teach_scales == "each" else (0,)
        missing = sorted(set(scales) - set(net.scales))
        if missing:
            raise ValueError(f"loss.teacher={self.teacher_path!r} has no head at scales {missing} (its scales: {list(net.scales)}): "
                             "teach_scales=finest teaches scale 0 only")
        return {s: out.disp.float() for s, out in net(image.float().contiguous(), scales=tuple(scales)).items()}

    @float32_region
    def teach(self, outputs: Mapping[int, HeadOutput], teacher: Mapping[int, Tensor] | Tensor, alpha3: float | None = None) -> LossOutput:
        """The student's loss for ``{scale: HeadOutput}`` (each with ``sigma``) against the teacher's
        disparities ``{scale: (B, 1, h_s, w_s)}`` (or one ``(B, 1, H, W)`` for every scale), all
        compared at the size of the teacher's finest; terms ``self/{s}`` (the log-likelihood),
        ``l1/{s}`` (the plain ``|d_s − t_s|``) and ``uniformizing/{s}``."""
        alpha3 = self.uniformizing_weight if alpha3 is None else alpha3
        scales = sorted(outputs) if self.teach_scales == "each" else [min(outputs)]
        if isinstance(teacher, Tensor):
            teacher = {s: teacher for s in scales}
        missing = [s for s in scales if s not in teacher]
        if missing:
            raise ValueError(f"the teacher's disparities lack scales {missing}")
        size = tuple(teacher[min(teacher)].shape[-2:])
        terms: dict[str, Tensor] = {}
        total, parts = 0.0, {"self": 0.0}
        for s in scales:
            out = outputs[s]
            if out.sigma is None:
                raise ValueError("trained_uncertainty=self needs the student's σ: model.depth_net.sigma=exp (the trained_uncertainty=self group sets it)")
            error = (upsampled(out.disp, size) - upsampled(teacher[s], size)).abs()
            nll = laplacian_nll(error, upsampled(out.sigma, size)).mean()
            loss = nll
            terms[f"self/{s}"], terms[f"l1/{s}"] = nll.detach(), error.mean().detach()
            parts["self"] = parts["self"] + nll
            if out.prob is not None:
                uniform = uniformizing_loss(out.prob, None, self.uniformizing_variant, norm=self.uniformizing_norm, scope=self.uniformizing_scope,
                                            delta=self.uniformizing_delta)
                terms[f"uniformizing/{s}"] = uniform.detach()
                if alpha3:
                    loss = loss + alpha3 * uniform
                    parts["uniformizing"] = parts.get("uniformizing", 0.0) + alpha3 * uniform
            terms[f"loss/{s}"] = loss.detach()
            total = total + loss
        n = len(scales)
        return LossOutput(loss=total / n, terms=terms, parts={k: v / n for k, v in parts.items()})
