"""The training objective: ``L_final = L_p + α₂ L_smooth + α₃ L_u`` per scale (paper Eq. 10).

Per scale s (Monodepth2's ``compute_losses``):

1. the head's disparity is upsampled (bilinear) to the input size (``v1_multiscale=False``, the
   default) and turned into depth with :func:`~depthbins.geometry.disparity.disp_to_depth`;
2. every source frame is warped into the target (:func:`~depthbins.geometry.view_synthesis.synthesize`);
3. ``L_p`` = mean of the per-pixel minimum over identity and reprojection errors (auto-masking);
4. ``L_smooth`` uses the *decoder-scale* disparity divided by its per-image mean and the colour
   image at that scale, weighted by ``1/2^s``;
5. ``L_u`` (discrete heads) is the uniformizing loss on that scale's probability volume over the
   pixels auto-masking kept at that scale.

The total is the mean over scales. With velocity supervision (``supervision=mv``) the step adds
``velocity_weight · L_v`` once (:meth:`~SelfSupervisedObjective.add_velocity`, :mod:`depthbins.losses.velocity`):
it reads only the poses, not a scale. Because the identity errors compare the *unwarped* sources at
the loss resolution, they do not depend on the scale: they are computed once per step (once per
scale only with ``v1_multiscale``). Fresh tie-breaking noise is drawn per scale, as Monodepth2 does.

:meth:`SelfSupervisedObjective.forward` is the whole of Eq. 10; its parts — the inputs of a scale
(:meth:`~SelfSupervisedObjective.scale_inputs`), one scale's loss (:meth:`~SelfSupervisedObjective.scale_loss`)
and the mean over scales (:meth:`~SelfSupervisedObjective.combine`) — are what the training step's
per-image staging (:mod:`depthbins.staging`) calls on a few images at a time.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import torch
import torch.nn as nn
import torch.nn.functional as F
from torch import Tensor

from depthbins.discretization.base import HeadOutput
from depthbins.geometry.disparity import DepthRange
from depthbins.geometry.view_synthesis import pixel_rays, synthesize_checked
from depthbins.losses.photometric import IDENTITY_NOISE, min_reprojection, photometric_error, select_min, tie_broken_identity
from depthbins.losses.ssim import TargetStatistics, target_statistics
from depthbins.losses.smoothness import edge_aware_smoothness, mean_normalise
from depthbins.losses.uniformizing import NORMS, SCOPES, VARIANTS, mask_to_weights, uniformizing_loss
from depthbins.losses.velocity import SCALES, MotionScale, velocity_loss
from depthbins.precision import float32_region


@dataclass
class ScaleInputs:
    """What one scale's loss reads besides the head's output, for a batch or some of its images:
    ``target (B, 3, H, W)``, ``sources (B, S, 3, H, W)``, ``K (B, 4, 4)``, ``rays (B, H, W, 3)`` and
    ``stats`` at the loss resolution, ``identity`` the tie-broken identity errors (or ``None``),
    ``colour`` the target at the scale's own resolution (smoothness), ``T (B, S, 4, 4)``."""

    scale: int
    target: Tensor
    sources: Tensor
    K: Tensor
    rays: Tensor
    stats: TargetStatistics | None
    identity: Tensor | None
    colour: Tensor
    T: Tensor

    def images(self, sl: slice, T: Tensor | None = None) -> ScaleInputs:
        """The same inputs for the images ``sl`` (with poses ``T``, default the batch's sliced)."""
        stats = None if self.stats is None else TargetStatistics(self.stats.padded[sl], self.stats.mean[sl], self.stats.mean_sq[sl])
        return ScaleInputs(self.scale, self.target[sl], self.sources[sl], self.K[sl], self.rays[sl], stats,
                           None if self.identity is None else self.identity[sl], self.colour[sl], self.T[sl] if T is None else T)


@dataclass
class ScaleLoss:
    """One scale's loss and what is logged of it: ``loss`` = ``photometric_part`` (L_p + α₂ L_smooth / 2^s)
    + α₃ ``uniform``; ``valid (B, H, W)`` the auto-mask, ``warped (B, S, 3, H, W)`` (the staged step keeps it only for ``keep_maps``)."""

    loss: Tensor
    photometric_part: Tensor
    photometric: Tensor
    smooth: Tensor
    valid: Tensor
    warped: Tensor | None
    grid_nonfinite: Tensor
    valid_share: Tensor
    uniform: Tensor | None = None
    uniform_argmax: Tensor | None = None
    log_likelihood: Tensor | None = None

    def terms(self, scale: int) -> dict[str, Tensor]:
        out = {"grid_nonfinite": self.grid_nonfinite, "photometric": self.photometric, "smoothness": self.smooth, "uniformizing": self.uniform,
               "uniformizing_argmax": self.uniform_argmax, "automask_valid": self.valid_share, "log_likelihood": self.log_likelihood}
        return {f"{name}/{scale}": value.detach() for name, value in out.items() if value is not None}


@dataclass
class LossOutput:
    """``loss``: scalar to optimise; ``terms``: detached scalars for logging (``"photometric/0"`` …);
    ``maps``: per-pixel tensors for plots (``"automask/0"`` (B, H, W) bool, ``"warped/0"`` (B, S, 3, H, W))."""

    loss: Tensor
    terms: dict[str, Tensor] = field(default_factory=dict)
    maps: dict[str, Tensor] = field(default_factory=dict)
    #: the loss split into its parts (``photometric`` = L_p + α₂ L_smooth, ``uniformizing`` = α₃ L_u,
    #: each averaged over scales; they sum to ``loss``), with their gradients unless the step was staged
    parts: dict[str, Tensor] = field(default_factory=dict)


class SelfSupervisedObjective(nn.Module):
    """Photometric + smoothness + uniformizing loss over all scales (Eq. 10).

    Args:
        ssim_weight: α₁ (0.85).
        smoothness_weight: α₂ (1e-3).
        uniformizing_weight: α₃ (1.0); 0 disables the term (it is still logged for discrete heads).
        uniformizing_variant, uniformizing_norm, uniformizing_scope, uniformizing_delta: see
            :mod:`depthbins.losses.uniformizing`.
        uniformizing_warmup_steps: ramp α₃ linearly from 0 to its value over the first steps
            (0 = the paper's constant α₃; ``docs/uniformizing.md`` measures why a ramp helps).
        automask: Monodepth2's auto-masking (off = ``disable_automasking``).
        avg_reprojection: average instead of minimum over sources.
        v1_multiscale: compute each scale's losses at that scale's resolution (Monodepth2 option).
        identity_noise: tie-breaking noise σ.
        align_corners: ``grid_sample`` convention (see :mod:`depthbins.geometry.view_synthesis`).
        min_depth, max_depth: only to read older configs: the range is the depth network's, which
            :class:`~depthbins.model.DepthPoseModel` hands over (:meth:`bind_depth_range`); given,
            they must equal it.
        keep_maps: return warped images and masks in ``maps`` (for logging).
        compile: run the photometric error (SSIM + L1) and the sampling grid through
            ``torch.compile`` (:mod:`depthbins.compiling`; an execution choice, ``accel.compile``):
            the same values to float32 round-off; eager with a warning where compiling fails.
        velocity_weight: the weight of the velocity loss ``L_v`` (:mod:`depthbins.losses.velocity`;
            PackNet's 0.05 under ``supervision=mv``, 0 = not optimised; logged whenever the batch
            carries the distances).
        velocity_scale: ``network`` (PackNet's literal L_v: the network's units must become metres)
            or ``tracked`` (one tracked scalar turns them into metres, :class:`~depthbins.losses.velocity.MotionScale`);
            :mod:`depthbins.losses.velocity` says why ``supervision=mv`` tracks it.
        velocity_momentum: the tracked scale's moving-average momentum per step.
        log_likelihood: Poggi et al.'s Log: the per-pixel minimum reprojection error (after
            auto-masking) enters as ``pe/σ + log σ`` with the head's ``σ`` (``model.depth_net.sigma``;
            :mod:`depthbins.losses.likelihood`); ``photometric/{s}`` still logs the plain error and
            ``log_likelihood/{s}`` the term optimised (``trained_uncertainty=log`` sets it).
    """

    def __init__(self, ssim_weight: float = 0.85, smoothness_weight: float = 1e-3, uniformizing_weight: float = 1.0,
                 uniformizing_variant: str = "ii", uniformizing_norm: str = "abs", uniformizing_scope: str = "image",
                 uniformizing_delta: float | None = None, uniformizing_warmup_steps: int = 0, automask: bool = True,
                 avg_reprojection: bool = False, v1_multiscale: bool = False, identity_noise: float = IDENTITY_NOISE,
                 align_corners: bool = False, min_depth: float | None = None, max_depth: float | None = None,
                 keep_maps: bool = False, compile: bool = False, velocity_weight: float = 0.0, velocity_scale: str = "network",
                 velocity_momentum: float = 0.9, log_likelihood: bool = False):
        super().__init__()
        self.log_likelihood = bool(log_likelihood)
        if not velocity_weight >= 0.0:
            raise ValueError(f"loss.velocity_weight must be >= 0, got {velocity_weight}")
        if velocity_scale not in SCALES:
            raise ValueError(f"loss.velocity_scale must be one of {SCALES}, got {velocity_scale!r}")
        self.velocity_weight = float(velocity_weight)
        self.velocity_scale = velocity_scale
        # a checkpoint's state dict has the scale only where it was tracked (older checkpoints load as before)
        self.motion_scale = MotionScale(velocity_momentum) if velocity_scale == "tracked" else None
        if uniformizing_variant not in VARIANTS:
            raise ValueError(f"loss.uniformizing_variant must be one of {VARIANTS}, got {uniformizing_variant!r}")
        if uniformizing_norm not in NORMS:
            raise ValueError(f"loss.uniformizing_norm must be one of {NORMS}, got {uniformizing_norm!r}")
        if uniformizing_scope not in SCOPES:
            raise ValueError(f"loss.uniformizing_scope must be one of {SCOPES}, got {uniformizing_scope!r}")
        if not 0.0 <= ssim_weight <= 1.0:
            raise ValueError(f"loss.ssim_weight (alpha1) must lie in [0, 1], got {ssim_weight}")
        if uniformizing_warmup_steps < 0:
            raise ValueError(f"loss.uniformizing_warmup_steps must be >= 0, got {uniformizing_warmup_steps}")
        self.ssim_weight = ssim_weight
        self.smoothness_weight = smoothness_weight
        self.uniformizing_weight = uniformizing_weight
        self.uniformizing_variant = uniformizing_variant
        self.uniformizing_norm = uniformizing_norm
        self.uniformizing_scope = uniformizing_scope
        self.uniformizing_delta = uniformizing_delta
        self.uniformizing_warmup_steps = int(uniformizing_warmup_steps)
        self.automask = automask
        self.avg_reprojection = avg_reprojection
        self.v1_multiscale = v1_multiscale
        self.identity_noise = identity_noise
        self.align_corners = align_corners
        self._stated_range = (min_depth, max_depth)
        self.depth_range: DepthRange | None = None
        self.keep_maps = keep_maps
        self.compile = bool(compile)

    def bind_depth_range(self, depth_range: DepthRange) -> SelfSupervisedObjective:
        """Take the depth network's range (the objective converts disparity to depth with it);
        ``ValueError`` when the objective was configured with another one. Returns the objective."""
        depth_range.check_agrees(*self._stated_range, "the objective (loss.min_depth / loss.max_depth)")
        self.depth_range = depth_range
        return self

    def _range(self) -> DepthRange:
        if self.depth_range is None:
            raise RuntimeError("the objective has no depth range: build it into a DepthPoseModel (which hands it the depth network's) "
                               "or call bind_depth_range(DepthRange(min_depth, max_depth))")
        return self.depth_range

    @float32_region
    def forward(self, outputs: Mapping[int, HeadOutput], target: Sequence[Tensor], sources: Sequence[Tensor], T: Tensor, K: Sequence[Tensor],
                monitors: bool = False, step: int | None = None) -> LossOutput:
        """The paper's L_final (Eq. 10) for one batch: photometric, smoothness and uniformizing terms over the scales.

        Args:
            outputs: ``{scale: HeadOutput}`` from the depth net.
            target: per scale, the un-augmented target ``(B, 3, H/2^s, W/2^s)``.
            sources: per scale, the un-augmented sources ``(B, S, 3, H/2^s, W/2^s)`` (only scale 0 is read
                unless ``v1_multiscale``).
            T: ``(B, S, 4, 4)`` target → source transforms.
            K: per scale, ``(B, 4, 4)`` intrinsics.
            monitors: also compute ``uniformizing_argmax/{s}`` (the gradient-free L_u^(i)); an argmax
                over the volume, so only at logging steps.
            step: the optimiser step (for ``uniformizing_warmup_steps``; ``None`` = after the warm-up).
        """
        inputs = self.scale_inputs(sorted(outputs), target, sources, T, K)
        alpha3 = self.alpha3(step)
        return self.combine({s: self.scale_loss(outputs[s], inputs[s], alpha3, monitors) for s in sorted(outputs)}, alpha3)

    def alpha3(self, step: int | None) -> float:
        """α₃ at ``step``: ``uniformizing_weight × min(1, step / warmup)`` (no ramp without a warm-up)."""
        if not self.uniformizing_warmup_steps or step is None:
            return self.uniformizing_weight
        return self.uniformizing_weight * min(1.0, max(0, int(step)) / self.uniformizing_warmup_steps)

    def scale_inputs(self, scales: Sequence[int], target: Sequence[Tensor], sources: Sequence[Tensor], T: Tensor, K: Sequence[Tensor]) -> dict[int, ScaleInputs]:
        """``{scale: ScaleInputs}``; what depends only on the loss resolution (the rays, the target's
        SSIM statistics, the identity errors) computed once per resolution, the tie-breaking noise
        drawn per scale."""
        rays: dict[int, Tensor] = {}
        stats: dict[int, TargetStatistics | None] = {}
        identity: dict[int, Tensor] = {}
        out = {}
        for scale in scales:
            at = scale if self.v1_multiscale else 0
            tgt, src = target[at], sources[at]
            if at not in rays:
                rays[at] = pixel_rays(K[at], *tgt.shape[-2:])
                stats[at] = target_statistics(tgt) if self.ssim_weight else None
                if self.automask:
                    identity[at] = photometric_error(src, tgt, self.ssim_weight, stats[at], compiled=self.compile)
            noisy = tie_broken_identity(identity[at], self.identity_noise, self.avg_reprojection) if self.automask else None
            out[scale] = ScaleInputs(scale, tgt, src, K[at], rays[at], stats[at], noisy, target[scale], T)
        return out

    def scale_loss(self, out: HeadOutput, inputs: ScaleInputs, alpha3: float, monitors: bool = False) -> ScaleLoss:
        """One scale's loss: photometric + α₂ smoothness / 2^s + α₃ L_u (Eq. 10), and its terms."""
        H, W = inputs.target.shape[-2:]
        loss_map, valid, warped, grid_nonfinite = self.photometric_map(self.depth_at(out.disp, (H, W)), inputs)
        photometric = loss_map.mean()
        nll = None
        if self.log_likelihood:  # Poggi's Log: pe/σ + log σ on the auto-masked minimum (losses/likelihood.py)
            from depthbins.losses.likelihood import laplacian_nll, upsampled

            if out.sigma is None:
                raise ValueError("loss.log_likelihood=true needs the decoder's σ: model.depth_net.sigma=exp (the trained_uncertainty=log group sets both)")
            nll = laplacian_nll(loss_map, upsampled(out.sigma, (H, W))).mean()
        smooth = edge_aware_smoothness(mean_normalise(out.disp), inputs.colour)
        loss = (photometric if nll is None else nll) + self.smoothness_weight * smooth / (2**inputs.scale)
        result = ScaleLoss(loss=loss, photometric_part=loss, photometric=photometric.detach(), smooth=smooth.detach(), valid=valid,
                           warped=warped, grid_nonfinite=grid_nonfinite, valid_share=valid.float().mean().detach(),
                           log_likelihood=None if nll is None else nll.detach())
        if out.prob is not None:
            weights = mask_to_weights(valid, out.disp.shape[-2:])
            kwargs = dict(norm=self.uniformizing_norm, scope=self.uniformizing_scope, delta=self.uniformizing_delta)
            result.uniform = uniformizing_loss(out.prob, weights, self.uniformizing_variant, **kwargs)
            if alpha3:
                result.loss = loss + alpha3 * result.uniform
            if monitors and self.uniformizing_variant != "i":
                with torch.no_grad():
                    result.uniform_argmax = uniformizing_loss(out.prob, weights, "i", **kwargs)
        return result

    def depth_at(self, disp: Tensor, size: tuple[int, int]) -> Tensor:
        """The depth ``(B, 1, *size)`` of a normalised disparity ``(B, 1, h, w)`` upsampled (bilinear) to ``size``."""
        if disp.shape[-2:] != tuple(size):
            disp = F.interpolate(disp, list(size), mode="bilinear", align_corners=False)
        return self._range().to_depth(disp)[1]

    def photometric_map(self, depth: Tensor, inputs: ScaleInputs) -> tuple[Tensor, Tensor, Tensor, Tensor]:
        """``(loss_map (B, H, W), valid (B, H, W), warped (B, S, 3, H, W), grid_nonfinite)`` of ``depth
        (B, 1, H, W)``: every source warped into the target, the per-pixel minimum over their errors
        and, with auto-masking, the identity errors (Eqs. 1, 2)."""
        warped, grid_nonfinite = synthesize_checked(inputs.sources, depth, inputs.T, inputs.K, inputs.rays, self.align_corners, compiled=self.compile)
        reprojection = photometric_error(warped, inputs.target, self.ssim_weight, inputs.stats, compiled=self.compile)
        if inputs.identity is None:
            loss_map, valid = min_reprojection(reprojection, None, 0.0, self.avg_reprojection)
        else:
            loss_map, valid = select_min(reprojection.mean(1, keepdim=True) if self.avg_reprojection else reprojection, inputs.identity)
        return loss_map, valid, warped, grid_nonfinite

    def combine(self, results: Mapping[int, ScaleLoss], alpha3: float) -> LossOutput:
        """The mean over scales of their losses, with every scale's terms (and maps with ``keep_maps``)."""
        terms: dict[str, Tensor] = {}
        maps: dict[str, Tensor] = {}
        for scale, result in results.items():
            terms.update(result.terms(scale))
            terms[f"loss/{scale}"] = result.loss.detach()
            if self.keep_maps:
                maps[f"automask/{scale}"] = result.valid
                maps[f"warped/{scale}"] = result.warped.detach()
        if self.uniformizing_warmup_steps:
            terms["uniformizing_weight"] = torch.tensor(float(alpha3))
        n = len(results)
        parts = {"photometric": sum(r.photometric_part for r in results.values()) / n}
        if alpha3 and any(r.uniform is not None for r in results.values()):
            parts["uniformizing"] = sum(alpha3 * r.uniform for r in results.values() if r.uniform is not None) / n
        return LossOutput(loss=sum(r.loss for r in results.values()) / n, terms=terms, maps=maps, parts=parts)

    def metres_per_unit(self) -> float:
        """What the network's depth and translations are multiplied by to give metres: the tracked
        scale (``velocity_scale=tracked``), else 1."""
        return self.motion_scale.scale if self.motion_scale is not None else 1.0

    def add_velocity(self, losses: LossOutput, T: Tensor, distance: Tensor | None) -> LossOutput:
        """``losses`` with ``velocity_weight · L_v`` added to its loss (and ``parts["velocity"]``) and
        ``L_v`` in metres and the ratio of the predicted (times :meth:`metres_per_unit`) to the recorded mean
        distance in its terms (``velocity``, ``translation_ratio``: 1 once the poses are metric;
        ``metres_per_unit`` where tracked), for the ``(B, S, 4, 4)`` poses ``T`` whose first
        ``distance.shape[1]`` sources are temporal and ``distance (B, S_t)`` metres. Without
        distances: ``losses`` unchanged, or ``ValueError`` when the term is weighted."""
        if distance is None:
            if self.velocity_weight:
                raise ValueError("loss.velocity_weight > 0 needs the batches' recorded distances: data.motion=true (supervision=mv does both)")
            return losses
        T = T[:, : distance.shape[1]]
        lengths = torch.linalg.vector_norm(T[..., :3, 3].detach(), dim=-1)
        if self.motion_scale is not None:
            if self.training and torch.is_grad_enabled():
                self.motion_scale.update(lengths, distance)
            else:
                self.motion_scale.observe(lengths, distance)
        scale = self.metres_per_unit()
        term = velocity_loss(T, distance, scale)
        losses.terms["velocity"] = term.detach() * scale  # metres
        losses.terms["translation_ratio"] = scale * lengths.mean() / distance.to(lengths.dtype).mean().clamp_min(1e-6)
        if self.motion_scale is not None:
            losses.terms["metres_per_unit"] = torch.tensor(scale)
        if self.velocity_weight:
            weighted = self.velocity_weight * term
            losses.loss = losses.loss + weighted
            losses.parts["velocity"] = weighted
        return losses

    @float32_region
    @torch.no_grad()
    def constant_depth_photometric(self, disp: Tensor, target: Sequence[Tensor], sources: Sequence[Tensor], T: Tensor, K: Sequence[Tensor]) -> Tensor:
        """``L_p`` at scale 0 of a constant-depth predictor: every pixel at the per-image median of the
        depth that ``disp (B, 1, h, w)`` gives, warped with the same poses ``T`` (a floor to beat on
        data without depth ground truth; with auto-masking, as the model's ``photometric/0``)."""
        inputs = self.scale_inputs([0], target, sources, T, K)[0]
        depth = self.depth_at(disp, inputs.target.shape[-2:])
        depth = depth.flatten(1).median(1).values.view(-1, 1, 1, 1).expand_as(depth).contiguous()
        return self.photometric_map(depth, inputs)[0].mean()
