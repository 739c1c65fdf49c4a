"""The training objective: ``L_final = L_p + α₂ L_smooth + α₃ L_u`` per scale (paper Eq. 10).

Per scale s (Monodepth2's ``compute_losses``):

1. the head's disparity is upsampled (bilinear) to the input size (``v1_multiscale=False``, the
   default) and turned into depth with :func:`~depthbins.geometry.disp_to_depth`;
2. every source frame is warped into the target (:func:`~depthbins.geometry.synthesize`);
3. ``L_p`` = mean of the per-pixel minimum over identity and reprojection errors (auto-masking);
4. ``L_smooth`` uses the *decoder-scale* disparity divided by its per-image mean and the colour
   image at that scale, weighted by ``1/2^s``;
5. ``L_u`` (discrete heads) is the uniformizing loss on that scale's probability volume over the
   pixels auto-masking kept at that scale.

The total is the mean over scales. Because the identity errors compare the *unwarped* sources at
the loss resolution, they do not depend on the scale: they are computed once per step (once per
scale only with ``v1_multiscale``). Fresh tie-breaking noise is drawn per scale, as Monodepth2 does.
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
from depthbins.losses.staged import check_cut, stage, staged_value
from depthbins.losses.smoothness import edge_aware_smoothness, mean_normalise
from depthbins.losses.uniformizing import NORMS, SCOPES, VARIANTS, mask_to_weights, uniformizing_loss
from depthbins.precision import float32_region


#: ``loss.stage_images="auto"`` stages per image from this many pixels in a batch (B·H·W at the loss
#: resolution): at 416×128, B = 8 (426k pixels) per image saves 175 MB (continuous) to 433 MB
#: (ADDV-128) of the step's peak for 1.009× [1.00, 1.10] and [0.97, 1.06] of its time; at 64×192,
#: B = 4 (49k pixels, the main job) a few MB for 1.11× [1.03, 1.11] (``bench/README.md``).
AUTO_STAGE_PIXELS = 2**17


@dataclass
class _ScaleInputs:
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

    def images(self, sl: slice, T: Tensor) -> _ScaleInputs:
        """The same inputs for the images ``sl``, with their poses ``T`` (a leaf of the stage)."""
        stats = None if self.stats is None else TargetStatistics(self.stats.padded[sl], self.stats.mean[sl], self.stats.mean_sq[sl])
        return _ScaleInputs(self.scale, self.target[sl], self.sources[sl], self.K[sl], self.rays[sl], stats,
                            None if self.identity is None else self.identity[sl], self.colour[sl], T)


@dataclass
class _ScaleResult:
    """One scale's loss (``loss``, with its graph until staged) and what is logged of it."""

    loss: Tensor
    photometric_part: Tensor  # L_p + α₂ L_smooth / 2^s
    photometric: Tensor
    smooth: Tensor
    valid: Tensor  # (B, H, W) bool
    warped: Tensor  # (B, S, 3, H, W)
    grid_nonfinite: Tensor
    valid_share: Tensor
    uniform: Tensor | None = None
    uniform_argmax: Tensor | None = None
    every_image_valid: bool = True  # every image has a pixel that auto-masking keeps (L_u's mean over images)

    def detach_(self) -> None:
        self.loss, self.photometric_part, self.warped = self.loss.detach(), self.photometric_part.detach(), self.warped.detach()
        if self.uniform is not None:
            self.uniform = self.uniform.detach()

    @staticmethod
    def combine(results: Sequence[tuple[float, _ScaleResult]]) -> _ScaleResult:
        """The batch's result from per-image stages ``(share of the images, result)``: means weighted
        by the shares (every term is a mean over equally many pixels per image, or over images)."""

        def mean(name: str) -> Tensor | None:
            values = [getattr(r, name) for _, r in results]
            return None if values[0] is None else sum(share * v for (share, _), v in zip(results, values))

        return _ScaleResult(loss=mean("loss"), photometric_part=mean("photometric_part"), photometric=mean("photometric"),
                            smooth=mean("smooth"), valid=torch.cat([r.valid for _, r in results]),
                            warped=torch.cat([r.warped for _, r in results]),
                            grid_nonfinite=torch.stack([r.grid_nonfinite for _, r in results]).any(),
                            valid_share=mean("valid_share"), uniform=mean("uniform"), uniform_argmax=mean("uniform_argmax"))

    def terms(self, scale: int) -> dict[str, Tensor]:
        out = {f"grid_nonfinite/{scale}": self.grid_nonfinite, f"photometric/{scale}": self.photometric, f"smoothness/{scale}": self.smooth}
        if self.uniform is not None:
            out[f"uniformizing/{scale}"] = self.uniform.detach()
            if self.uniform_argmax is not None:
                out[f"uniformizing_argmax/{scale}"] = self.uniform_argmax
        out[f"automask_valid/{scale}"] = self.valid_share
        return out


@dataclass
class LossOutput:
    """``loss``: scalar to optimise; ``terms``: detached scalars for logging (``"photometric/0"`` …);
    ``maps``: per-pixel tensors for plots (``"automask/0"`` (B, H, W) bool, ``"warped/0"`` (B, S, 3, H, W))."""

    loss: Tensor
    terms: dict[str, Tensor] = field(default_factory=dict)
    maps: dict[str, Tensor] = field(default_factory=dict)
    #: the loss split into its parts (``photometric`` = L_p + α₂ L_smooth, ``uniformizing`` = α₃ L_u,
    #: each averaged over scales; they sum to ``loss``), with their gradients unless the backward was staged
    parts: dict[str, Tensor] = field(default_factory=dict)


class SelfSupervisedObjective(nn.Module):
    """Photometric + smoothness + uniformizing loss over all scales.

    Args:
        ssim_weight: α₁ (0.85).
        smoothness_weight: α₂ (1e-3).
        uniformizing_weight: α₃ (1.0); 0 disables the term (it is still logged for discrete heads).
        uniformizing_variant / uniformizing_norm / uniformizing_scope / uniformizing_delta: see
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
        compile: run the photometric error (SSIM + L1, the bulk of the loss's arithmetic) and the
            sampling grid through ``torch.compile`` (:mod:`depthbins.compiling`): the same
            values to float32 round-off, a faster step once compiled (tens of seconds at the first
            step on a CPU); falls back to eager with a warning where compiling fails.
            :class:`~depthbins.model.DepthPoseModel` turns on the discrete heads' compiled volume
            arithmetic with it (``ProbabilityEstimator.compiled``, :mod:`depthbins.discretization.volume`).
        staged_backward: differentiate each scale's loss down to its head's input, the head's
            parameters and the poses as soon as it is computed, and free its graph then
            (:mod:`depthbins.losses.staged`): the same gradients to float round-off, one scale's loss
            graph alive at a time instead of four, and the discrete heads' volumes never recomputed
            (:class:`~depthbins.model.DepthPoseModel` keeps them, ``ProbabilityEstimator.keep_volume``).
            Not for float16 features (``16-mixed``: the gradient scaler scales only the step's own backward).
            Off when the class is built directly; on in ``conf/loss/default.yaml``, which the jobs compose.
        keep_volumes: with ``staged_backward``, keep every discrete volume from its forward to its
            scale's stage (nothing recomputed); false: a volume over
            :data:`~depthbins.discretization.volume.CACHE_BYTES` is not kept (nor held for the
            occupancy: staged, the scale-0 loss is the step's peak and a held volume sits on it) and
            is recomputed at some pixels for the occupancy and wholly in its backward (ADDV-128's
            scale 0 at 416×128, B = 8: its 218 MB off the step's peak for more than one more logits
            convolution a step, ``bench/README.md``).
        stage_images: with ``staged_backward``, stage each scale's loss this many images at a time
            (0: the whole batch in one stage; ``"auto"``, the config's default: one image at a time
            from :data:`AUTO_STAGE_PIXELS` pixels in a batch at the loss resolution, else 0). The depth net then leaves its heads to the objective
            (:meth:`defers_heads`), which runs each head on a stage's images only, so that one
            stage's volume and loss graph are alive at a time (:meth:`_per_image`): the same values
            and gradients to float round-off. Not with ``uniformizing_scope="batch"`` (whose L_u
            pools the batch; the whole batch is one stage then), nor at a scale where some image
            has no pixel that auto-masking keeps (one stage for that scale, see :meth:`_per_image`).
    """

    def __init__(
        self,
        ssim_weight: float = 0.85,
        smoothness_weight: float = 1e-3,
        uniformizing_weight: float = 1.0,
        uniformizing_variant: str = "ii",
        uniformizing_norm: str = "abs",
        uniformizing_scope: str = "image",
        uniformizing_delta: float | None = None,
        uniformizing_warmup_steps: int = 0,
        automask: bool = True,
        avg_reprojection: bool = False,
        v1_multiscale: bool = False,
        identity_noise: float = IDENTITY_NOISE,
        align_corners: bool = False,
        min_depth: float | None = None,
        max_depth: float | None = None,
        keep_maps: bool = False,
        compile: bool = False,
        staged_backward: bool = False,
        keep_volumes: bool = True,
        stage_images: int | str = 0,
    ):
        super().__init__()
        if uniformizing_variant not in VARIANTS:
            raise ValueError(f"loss.uniformizing_variant must be one of {VARIANTS}, got {uniformizing_variant!r}")
        if uniformizing_norm not in NORMS:
            raise ValueError(f"loss.uniformizing_norm must be one of {NORMS}, got {uniformizing_norm!r}")
        if uniformizing_scope not in SCOPES:
            raise ValueError(f"loss.uniformizing_scope must be one of {SCOPES}, got {uniformizing_scope!r}")
        if not 0.0 <= ssim_weight <= 1.0:
            raise ValueError(f"loss.ssim_weight (alpha1) must lie in [0, 1], got {ssim_weight}")
        self.ssim_weight = ssim_weight
        self.smoothness_weight = smoothness_weight
        self.uniformizing_weight = uniformizing_weight
        self.uniformizing_variant = uniformizing_variant
        self.uniformizing_norm = uniformizing_norm
        self.uniformizing_scope = uniformizing_scope
        self.uniformizing_delta = uniformizing_delta
        if uniformizing_warmup_steps < 0:
            raise ValueError(f"loss.uniformizing_warmup_steps must be >= 0, got {uniformizing_warmup_steps}")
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
        self.staged_backward = bool(staged_backward)
        self.keep_volumes = bool(keep_volumes)
        if stage_images != "auto" and (isinstance(stage_images, bool) or not isinstance(stage_images, int) or stage_images < 0):
            raise ValueError(f"loss.stage_images must be an integer >= 0 (0 = the whole batch in one stage) or 'auto', got {stage_images!r}")
        self.stage_images = stage_images if stage_images == "auto" else int(stage_images)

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
    def forward(
        self,
        outputs: Mapping[int, HeadOutput],
        target: Sequence[Tensor],
        sources: Sequence[Tensor],
        T: Tensor,
        K: Sequence[Tensor],
        monitors: bool = False,
        step: int | None = None,
    ) -> LossOutput:
        """Args:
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
        scales = sorted(outputs)
        terms: dict[str, Tensor] = {}
        maps: dict[str, Tensor] = {}
        total = 0.0
        parts = {"photometric": 0.0, "uniformizing": 0.0}
        alpha3 = self.uniformizing_weight * self.uniformizing_ramp(step)
        staged = self.staged_backward and torch.is_grad_enabled()
        # Everything that depends only on the resolution, not on the scale's disparity, once per step:
        identity_cache: dict[int, Tensor] = {}
        rays_cache: dict[int, Tensor] = {}
        stats_cache: dict[int, TargetStatistics] = {}
        for scale in scales:
            out = outputs[scale]
            src_scale = scale if self.v1_multiscale else 0
            tgt = target[src_scale]
            src = sources[src_scale]
            H, W = tgt.shape[-2:]
            if src_scale not in rays_cache:
                rays_cache[src_scale] = pixel_rays(K[src_scale], H, W)
                stats_cache[src_scale] = target_statistics(tgt) if self.ssim_weight else None
            identity = None
            if self.automask:
                if src_scale not in identity_cache:
                    identity_cache[src_scale] = photometric_error(src, tgt, self.ssim_weight, stats_cache[src_scale], compiled=self.compile)
                # the tie-breaking noise, drawn for the whole batch (per-image stages slice it)
                identity = tie_broken_identity(identity_cache[src_scale], self.identity_noise, self.avg_reprojection)
            inputs = _ScaleInputs(scale, tgt, src, K[src_scale], rays_cache[src_scale], stats_cache[src_scale], identity, target[scale], T)
            result = None
            if out.deferred:
                per_stage = self.images_per_stage(H * W * tgt.shape[0])
                if staged and per_stage and self.uniformizing_scope == "image" and out.cut[0].dtype != torch.float16:
                    result = self._per_image(out, inputs, alpha3, monitors, per_stage)
                if result is None:  # the whole batch at once (see _per_image for when)
                    full = out.head(out.cut[0])
                    out.disp, out.prob, out.bins, out.volume = full.disp, full.prob, full.bins, full.volume
            # float16 features are left to the step's backward: the gradient scaler scales only that one
            stage_here = result is None and staged and bool(out.cut) and not any(t.dtype == torch.float16 for t in out.cut)
            if result is None:  # the whole batch in one go (per-image stages return their loss staged)
                result = self._scale_loss(out, inputs, alpha3, monitors)
            loss = result.loss
            parts["photometric"] = parts["photometric"] + result.photometric_part
            if result.uniform is not None and alpha3:
                parts["uniformizing"] = parts["uniformizing"] + alpha3 * result.uniform
            if stage_here:
                loss = stage(loss, (*out.cut, T), where=f"the loss at scale {scale}")
                parts = {k: v.detach() if isinstance(v, Tensor) else v for k, v in parts.items()}
            terms.update(result.terms(scale))
            terms[f"loss/{scale}"] = loss.detach()
            if self.keep_maps:
                maps[f"automask/{scale}"] = result.valid
                maps[f"warped/{scale}"] = result.warped.detach()
            total = total + loss
        total = total / len(scales)
        if self.uniformizing_warmup_steps:
            terms["uniformizing_weight"] = torch.tensor(float(alpha3))
        parts = {k: v / len(scales) for k, v in parts.items() if isinstance(v, Tensor)}
        return LossOutput(loss=total, terms=terms, maps=maps, parts=parts)

    def images_per_stage(self, pixels: int) -> int:
        """Images per stage (0: the whole batch) for a batch of ``pixels`` pixels (B·H·W) at the loss
        resolution: ``stage_images``, or for ``"auto"`` 1 from :data:`AUTO_STAGE_PIXELS` on."""
        if self.stage_images == "auto":
            return 1 if pixels >= AUTO_STAGE_PIXELS else 0
        return self.stage_images

    def defers_heads(self, pixels: int) -> bool:
        """Whether the depth net should leave its heads to this objective (``DepthNet(defer=True)``)
        for a batch of ``pixels`` pixels at the loss resolution: with the staged backward and
        per-image stages (:meth:`images_per_stage`), where the loss terms allow them
        (``uniformizing_scope="image"``)."""
        return self.staged_backward and bool(self.images_per_stage(pixels)) and self.uniformizing_scope == "image"

    def _scale_loss(self, out: HeadOutput, inputs: _ScaleInputs, alpha3: float, monitors: bool) -> _ScaleResult:
        """One scale's loss (photometric + α₂ smoothness / 2^s + α₃ L_u, Eq. 10) and its terms, for
        the images of ``inputs`` (the whole batch, or one per-image stage's)."""
        H, W = inputs.target.shape[-2:]
        disp = out.disp
        if disp.shape[-2:] != (H, W):
            disp = F.interpolate(disp, [H, W], mode="bilinear", align_corners=False)
        _, depth = self._range().to_depth(disp)
        warped, grid_nonfinite = synthesize_checked(inputs.sources, depth, inputs.T, inputs.K, inputs.rays, self.align_corners,
                                                     compiled=self.compile)
        reprojection = photometric_error(warped, inputs.target, self.ssim_weight, inputs.stats, compiled=self.compile)
        if inputs.identity is None:
            loss_map, valid = min_reprojection(reprojection, None, 0.0, self.avg_reprojection)
        else:
            loss_map, valid = select_min(reprojection.mean(1, keepdim=True) if self.avg_reprojection else reprojection, inputs.identity)
        photometric = loss_map.mean()
        smooth = edge_aware_smoothness(mean_normalise(out.disp), inputs.colour)
        loss = photometric + self.smoothness_weight * smooth / (2**inputs.scale)
        result = _ScaleResult(loss=loss, photometric_part=loss, photometric=photometric.detach(), smooth=smooth.detach(),
                              valid=valid, warped=warped, grid_nonfinite=grid_nonfinite, valid_share=valid.float().mean().detach())
        if out.prob is not None or out.volume is not None:
            weights = mask_to_weights(valid, out.disp.shape[-2:])
            kwargs = dict(norm=self.uniformizing_norm, scope=self.uniformizing_scope, delta=self.uniformizing_delta)
            uniform = uniformizing_loss(out.prob, weights, self.uniformizing_variant, volume=out.volume, **kwargs)
            if alpha3:
                result.loss = loss + alpha3 * uniform
            result.uniform = uniform
            result.every_image_valid = bool((weights.sum((1, 2, 3)) > 0).all())
            if monitors and self.uniformizing_variant != "i":
                with torch.no_grad():
                    result.uniform_argmax = uniformizing_loss(out.prob, weights, "i", volume=out.volume, **kwargs)
        return result

    def _per_image(self, out: HeadOutput, inputs: _ScaleInputs, alpha3: float, monitors: bool, per_stage: int) -> _ScaleResult | None:
        """A deferred head's scale in stages of ``per_stage`` images: each stage runs the head on its
        images' features, computes their loss and differentiates it down to those features, the
        head's parameters and their poses, then frees its graph — one stage's volume and loss graph
        alive at a time (:mod:`depthbins.losses.staged`). The terms are means over pixels or over
        images, so the batch's loss is the stages' losses weighted by their share of the images: the
        same value and gradients as the whole batch at once, to float round-off. ``None`` (the caller
        then takes the whole batch) when some image has no pixel that auto-masking keeps at this
        scale: L_u is averaged over the images that have one, a count only the whole batch knows."""
        x, params, T = out.cut[0], out.cut[1:], inputs.T
        B = x.shape[0]
        cut = (x, *params, T)
        grads: list[Tensor | None] = [torch.zeros_like(t) if t.requires_grad else None for t in cut]
        results: list[tuple[float, _ScaleResult]] = []
        disp, bins = [], []
        for start in range(0, B, per_stage):
            sl = slice(start, min(B, start + per_stage))
            share = (sl.stop - sl.start) / B
            x_b = x[sl].detach().requires_grad_(x.requires_grad)
            T_b = T[sl].detach().requires_grad_(T.requires_grad)
            head_out = out.head(x_b)
            result = self._scale_loss(head_out, inputs.images(sl, T_b), alpha3, monitors)
            if result.uniform is not None and not result.every_image_valid:
                return None
            leaves = [t for t in (x_b, *params, T_b) if t.requires_grad]
            if leaves and result.loss.requires_grad:
                if not results:  # every stage's graph has the same shape: one check
                    check_cut(result.loss, leaves, where=f"the loss at scale {inputs.scale}")
                stage_grads = iter(torch.autograd.grad(result.loss * share, leaves, allow_unused=True))
                for k, t in enumerate((x_b, *params, T_b)):
                    g = next(stage_grads) if t.requires_grad else None
                    if g is None:
                        continue
                    if k in (0, len(cut) - 1):  # the features and the poses: this stage's images
                        grads[k][sl] = g
                    else:  # the head's parameters: summed over the stages
                        grads[k] += g
            result.detach_()
            results.append((share, result))
            disp.append(head_out.disp.detach())
            if head_out.bins is not None:
                bins.append(head_out.bins.detach())
        out.disp = torch.cat(disp)
        out.bins = torch.cat(bins) if bins else None
        combined = _ScaleResult.combine(results)
        combined.loss = staged_value(combined.loss, cut, grads)
        return combined

    @float32_region
    @torch.no_grad()
    def constant_depth_photometric(self, disp: Tensor, target: Sequence[Tensor], sources: Sequence[Tensor], T: Tensor, K: Sequence[Tensor]) -> Tensor:
        """``L_p`` at scale 0 of a constant-depth predictor: every pixel at the per-image median of the
        depth that ``disp (B, 1, h, w)`` gives, warped with the same poses ``T`` (a floor to beat on
        data without depth ground truth; with auto-masking, as the model's ``photometric/0``)."""
        tgt, src = target[0], sources[0]
        H, W = tgt.shape[-2:]
        if disp.shape[-2:] != (H, W):
            disp = F.interpolate(disp, [H, W], mode="bilinear", align_corners=False)
        _, depth = self._range().to_depth(disp)
        depth = depth.flatten(1).median(1).values.view(-1, 1, 1, 1).expand_as(depth).contiguous()
        stats = target_statistics(tgt) if self.ssim_weight else None
        warped, _ = synthesize_checked(src, depth, T, K[0], pixel_rays(K[0], H, W), self.align_corners)
        reprojection = photometric_error(warped, tgt, self.ssim_weight, stats)
        identity = photometric_error(src, tgt, self.ssim_weight, stats) if self.automask else None
        return min_reprojection(reprojection, identity, self.identity_noise, self.avg_reprojection)[0].mean()

    def uniformizing_ramp(self, step: int | None) -> float:
        """The factor on α₃ at ``step``: ``min(1, step / warmup)`` (1 without a warm-up)."""
        if not self.uniformizing_warmup_steps or step is None:
            return 1.0
        return min(1.0, max(0, int(step)) / self.uniformizing_warmup_steps)
