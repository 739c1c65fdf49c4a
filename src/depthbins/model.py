"""One self-supervised step: depth of the target, poses to every source, the objective.

:class:`DepthPoseModel` is a plain ``nn.Module`` so the step can be benchmarked, exported and tested
without Lightning; :class:`~depthbins.lightning.module.DepthModule` wraps it.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import torch
import torch.nn as nn
from torch import Tensor

from depthbins.discretization.base import HeadOutput
from depthbins.losses.objective import LossOutput, SelfSupervisedObjective
from depthbins.metrics.health import head_health
from depthbins.networks.depth_net import DepthNet, PoseNet


@dataclass
class StepOutput:
    """``losses``: the objective's output; ``heads``: ``{scale: HeadOutput}``; ``T``: ``(B, S, 4, 4)``;
    ``health``: at monitor steps, the finest scale's :func:`~depthbins.metrics.health.head_health`."""

    losses: LossOutput
    heads: dict[int, HeadOutput]
    T: Tensor
    health: dict[str, float] | None = None


class DepthPoseModel(nn.Module):
    """Depth net 𝒟, pose net 𝒫 and the objective.

    Args:
        depth_net, pose_net, objective: the three parts.
        frame_offsets: frame ids, the first must be 0 (the target), e.g. ``(0, -1, 1)``.
        channels_last: run both networks on channels-last tensors (weights and activations). The
            same function to float round-off, and faster convolutions on CPUs (oneDNN) and on GPUs
            with tensor cores; the objective still sees ordinary tensors (``accel.channels_last``).
        staging: how the training step's backward is scheduled (``accel.staging``; :mod:`depthbins.staging`):
            ``auto``, ``images``, ``scales`` or ``off`` (one backward over the whole step).
        compile: the discrete heads' softmax and soft-argmax through ``torch.compile`` in training
            (``accel.compile``; :func:`depthbins.discretization.base.volume`).
        stereo: the last source is the other camera's frame, warped with the batch's fixed
            ``stereo_T`` instead of a pose (Monodepth2's ``"s"``). With ``frame_offsets=(0,)`` the
            pose net is not used (stereo-only) and frozen.

    With a :class:`~depthbins.losses.likelihood.SelfTeachingObjective` (``trained_uncertainty=self``) the
    step is the student's: the depth net's outputs against the teacher's disparity of the same
    image, no poses (the pose net is frozen, ``T`` the identity). A decoder that predicts ``σ``
    (``trained_uncertainty=log|self``) trains unstaged: the staged step runs the heads itself, not the σ
    convolutions (staging changes no value, only the backward's schedule).
    """

    def __init__(self, depth_net: DepthNet, pose_net: PoseNet, objective: SelfSupervisedObjective, frame_offsets: Sequence[int] = (0, -1, 1),
                 channels_last: bool = False, stereo: bool = False, staging: str = "off", compile: bool = False):
        super().__init__()
        from depthbins.config import frame_offsets_problem

        offsets = [int(f) for f in frame_offsets]
        problem = frame_offsets_problem(offsets, stereo)
        if problem:
            raise ValueError(f"data.frame_offsets={list(frame_offsets)!r}: {problem}")
        self.stereo = bool(stereo)
        from depthbins.staging import images_per_stage

        images_per_stage(staging, 1, 1)  # validates
        self.staging = staging
        self.depth_net = depth_net
        self.pose_net = pose_net
        self.objective = objective
        objective.bind_depth_range(depth_net.depth_range)  # one range, the network's; a disagreeing copy is refused
        self.source_offsets = offsets[1:]
        self.teaching = hasattr(objective, "teach")
        if getattr(objective, "log_likelihood", False) and depth_net.decoder.sigma is None:
            raise ValueError("loss.log_likelihood=true needs the decoder's σ: model.depth_net.sigma=exp (the trained_uncertainty=log group sets both)")
        if self.teaching and depth_net.decoder.sigma is None:
            raise ValueError("trained_uncertainty=self needs the student's σ: model.depth_net.sigma=exp (the trained_uncertainty=self group sets it)")
        if self.teaching and stereo:
            raise ValueError("trained_uncertainty=self trains on the teacher's disparities only: use supervision=m (data.stereo=false)")
        if depth_net.decoder.sigma is not None:
            self.staging = "off"  # the staged step runs the heads, not the σ convolutions (class docstring)
        if not self.source_offsets or self.teaching:  # stereo-only or a student: no pose to predict (DDP must not wait for its gradients)
            self.pose_net.requires_grad_(False)
        if compile:
            from depthbins.discretization.base import VolumeHead

            for head in depth_net.modules():
                if isinstance(head, VolumeHead):
                    head.compile_volume = True
        self.channels_last = bool(channels_last)
        if self.channels_last:
            self.depth_net.to(memory_format=torch.channels_last)
            self.pose_net.to(memory_format=torch.channels_last)

    def poses(self, target_aug: Tensor, sources_aug: Tensor, stereo_T: Tensor | None = None) -> Tensor:
        """``(B, S, 4, 4)`` target → source transforms from the augmented images (and, with stereo,
        the batch's fixed ``stereo_T (B, 4, 4)`` for the last source).

        Each pair goes through the pose net separately and in temporal order: batching the pairs
        would change the BatchNorm statistics (and so the numbers) relative to Monodepth2.
        """
        layout = torch.channels_last if self.channels_last else torch.contiguous_format
        Ts = [self.pose_net.relative_pose(target_aug, sources_aug[:, i].contiguous(memory_format=layout), f) for i, f in enumerate(self.source_offsets)]
        if self.stereo:
            if stereo_T is None:
                raise ValueError("a stereo model needs the batch's stereo_T (data.stereo=true)")
            Ts.append(stereo_T.to(target_aug.dtype))
        return torch.stack(Ts, 1)

    def forward(self, target: Sequence[Tensor], sources: Sequence[Tensor], K: Sequence[Tensor], target_aug: Tensor, sources_aug: Tensor, monitors: bool = False,
                step: int | None = None, stereo_T: Tensor | None = None, distance: Tensor | None = None) -> StepOutput:
        """One training step's losses: both networks forward, every source warped into the target, the objective's terms.

        Args:
            target: per scale ``(B, 3, H/2^s, W/2^s)`` un-augmented target in [0, 1].
            sources: per scale ``(B, S, 3, …)`` un-augmented sources (scale 0 suffices by default).
            K: per scale ``(B, 4, 4)`` intrinsics.
            target_aug, sources_aug: the colour-augmented scale-0 images the networks see.
            monitors: compute the logging-only terms (see :class:`~depthbins.losses.objective.SelfSupervisedObjective`).
            step: the optimiser step (the objective's α₃ warm-up reads it).
            stereo_T: ``(B, 4, 4)`` for stereo models (see the class docstring).
            distance: ``(B, S_t)`` metres the camera moved to each temporal source (``data.motion``):
                the objective's velocity term (:meth:`~depthbins.losses.objective.SelfSupervisedObjective.add_velocity`).
        """
        if self.channels_last:
            target_aug = target_aug.contiguous(memory_format=torch.channels_last)
        if self.teaching:  # Self-Teaching: the student against the teacher, no poses (class docstring)
            heads = self.depth_net(target_aug)
            losses = self.objective.teach(heads, self.objective.teacher_disparity(target_aug), self.objective.alpha3(step))
            if distance is not None and self.objective.velocity_weight:
                raise ValueError("trained_uncertainty=self has no poses to hold to the recorded motion: drop supervision=mv")
            B, S = target_aug.shape[0], len(self.source_offsets) + int(self.stereo)
            T = torch.eye(4, dtype=target_aug.dtype, device=target_aug.device).expand(B, S, 4, 4)
            return StepOutput(losses=losses, heads=heads, T=T, health=head_health(heads[min(heads)]) if monitors else None)
        if self.staging != "off" and torch.is_grad_enabled():
            from depthbins.staging import staged_step

            out = staged_step(self, target, sources, K, target_aug, sources_aug, monitors, step, stereo_T)
        else:
            heads = self.depth_net(target_aug)
            T = self.poses(target_aug, sources_aug, stereo_T)
            losses = self.objective(heads, target, sources, T, K, monitors=monitors, step=step)
            out = StepOutput(losses=losses, heads=heads, T=T, health=head_health(heads[min(heads)]) if monitors else None)
        out.losses = self.objective.add_velocity(out.losses, out.T, distance)
        return out
