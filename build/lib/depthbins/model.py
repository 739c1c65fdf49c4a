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
from depthbins.networks.depth_net import DepthNet, PoseNet


@dataclass
class StepOutput:
    """``losses``: the objective's output; ``heads``: ``{scale: HeadOutput}``; ``T``: ``(B, S, 4, 4)``."""

    losses: LossOutput
    heads: dict[int, HeadOutput]
    T: Tensor


class DepthPoseModel(nn.Module):
    """Depth net 𝒟, pose net 𝒫 and the objective.

    Args:
        depth_net, pose_net, objective: the three parts.
        frame_offsets: frame ids, the first must be 0 (the target), e.g. ``(0, -1, 1)``.
        channels_last: run both networks on channels-last tensors (weights and activations). The
            same function to float round-off, and faster convolutions on CPUs (oneDNN) and on GPUs
            with tensor cores; the objective still sees ordinary tensors.
    """

    def __init__(self, depth_net: DepthNet, pose_net: PoseNet, objective: SelfSupervisedObjective, frame_offsets: Sequence[int] = (0, -1, 1),
                 channels_last: bool = False):
        super().__init__()
        offsets = [int(f) for f in frame_offsets]
        if not offsets or offsets[0] != 0 or len(set(offsets)) != len(offsets) or len(offsets) < 2:
            raise ValueError(f"data.frame_offsets must start with 0 and name distinct source frames, got {list(frame_offsets)}")
        self.depth_net = depth_net
        self.pose_net = pose_net
        self.objective = objective
        self.source_offsets = offsets[1:]
        self.channels_last = bool(channels_last)
        if self.channels_last:
            self.depth_net.to(memory_format=torch.channels_last)
            self.pose_net.to(memory_format=torch.channels_last)

    def poses(self, target_aug: Tensor, sources_aug: Tensor) -> Tensor:
        """``(B, S, 4, 4)`` target → source transforms from the augmented images.

        Each pair goes through the pose net separately and in temporal order: batching the pairs
        would change the BatchNorm statistics (and so the numbers) relative to Monodepth2.
        """
        layout = torch.channels_last if self.channels_last else torch.contiguous_format
        Ts = [self.pose_net.relative_pose(target_aug, sources_aug[:, i].contiguous(memory_format=layout), f) for i, f in enumerate(self.source_offsets)]
        return torch.stack(Ts, 1)

    def forward(self, target: Sequence[Tensor], sources: Sequence[Tensor], K: Sequence[Tensor], target_aug: Tensor, sources_aug: Tensor, monitors: bool = False,
                step: int | None = None) -> StepOutput:
        """Args:
        target: per scale ``(B, 3, H/2^s, W/2^s)`` un-augmented target in [0, 1].
        sources: per scale ``(B, S, 3, …)`` un-augmented sources (scale 0 suffices by default).
        K: per scale ``(B, 4, 4)`` intrinsics.
        target_aug, sources_aug: the colour-augmented scale-0 images the networks see.
        monitors: compute the logging-only terms (see :class:`SelfSupervisedObjective`).
        step: the optimiser step (the objective's α₃ warm-up reads it).
        """
        if self.channels_last:
            target_aug = target_aug.contiguous(memory_format=torch.channels_last)
        heads = self.depth_net(target_aug)
        T = self.poses(target_aug, sources_aug)
        losses = self.objective(heads, target, sources, T, K, monitors=monitors, step=step)
        return StepOutput(losses=losses, heads=heads, T=T)
