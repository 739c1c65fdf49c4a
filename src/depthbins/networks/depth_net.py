"""The depth network 𝒟(I_t) and the pose network 𝒫(I_a, I_b) (paper Sec. 3.1)."""

from __future__ import annotations

import functools
from collections.abc import Callable, Sequence

import torch
import torch.nn as nn
from torch import Tensor

from depthbins.discretization.base import DiscretizationHead, HeadOutput

from depthbins.geometry.disparity import NET_MAX_DEPTH, NET_MIN_DEPTH, DepthRange
from depthbins.geometry.pose import transformation_from_parameters
from depthbins.precision import float32_region
from depthbins.networks.depth_decoder import DepthDecoder
from depthbins.networks.pose_decoder import PoseDecoder
from depthbins.networks.resnet_encoder import ResnetEncoder


def with_depth_range(head: Callable[..., DiscretizationHead], depth_range: DepthRange) -> Callable[[int], DiscretizationHead]:
    """The head factory with the network's range bound, for the heads that place bins in metres
    (those whose class sets ``needs_depth_range``: UD, SID); other factories are returned as they are."""
    target = head
    while isinstance(target, functools.partial):
        target = target.func
    if not getattr(target, "needs_depth_range", False):
        return head
    return functools.partial(head, depth_range=depth_range)


class DepthNet(nn.Module):
    """ResNet encoder + depth decoder with a discretisation head.

    ``forward(image (B, 3, H, W) in [0, 1])`` → ``{scale: HeadOutput}``. ``encoder`` / ``decoder``
    load Monodepth2's ``encoder.pth`` / ``depth.pth`` respectively. The network owns its depth range
    (``min_depth``, ``max_depth``: 0.1–100 m by default, Monodepth2's) as ``depth_range``: it
    converts with it (:meth:`to_depth`), hands it to the heads that place bins in metres (UD in
    depth, SID) and :class:`~depthbins.model.DepthPoseModel` hands it to the objective.

    ``sigma`` (``null`` | ``exp`` | ``softplus``) and ``dropout`` (a probability) go to the decoder
    (:class:`~depthbins.networks.depth_decoder.DepthDecoder`): a learned per-pixel σ at every scale
    (``trained_uncertainty=log|self``) and Monte Carlo dropout (``trained_uncertainty=drop``).
    """

    def __init__(self, head: Callable[[int], DiscretizationHead], num_layers: int = 18, pretrained: bool = True, scales: Sequence[int] = (0, 1, 2, 3), weights_path: str | None = None,
                 min_depth: float = NET_MIN_DEPTH, max_depth: float = NET_MAX_DEPTH, sigma: str | None = None, dropout: float = 0.0):
        super().__init__()
        self.depth_range = DepthRange(min_depth, max_depth)  # validates; the run's one copy
        self.encoder = ResnetEncoder(num_layers, pretrained, 1, weights_path)
        self.decoder = DepthDecoder(self.encoder.num_ch_enc, with_depth_range(head, self.depth_range), scales, sigma=sigma, dropout=dropout)

    @property
    def min_depth(self) -> float:
        return self.depth_range.min_depth

    @property
    def max_depth(self) -> float:
        return self.depth_range.max_depth

    def to_depth(self, disp: Tensor) -> tuple[Tensor, Tensor]:
        """Normalised disparity → ``(scaled disparity, depth)`` in this network's range — the one
        place evaluation, prediction and the plots convert (``disp_to_depth`` with ``min_depth`` /
        ``max_depth``, the config keys of the same names)."""
        return self.depth_range.to_depth(disp)

    @property
    def scales(self) -> tuple[int, ...]:
        return self.decoder.scales

    def forward(self, image: Tensor, scales: Sequence[int] | None = None) -> dict[int, HeadOutput]:
        """``scales``: which heads to run (default all; ``(0,)`` for evaluation and prediction)."""
        return self.decoder(self.encoder(image), scales)

    def head_inputs(self, image: Tensor, scales: Sequence[int] | None = None) -> dict[int, Tensor]:
        """``{scale: the features its head reads}`` (:meth:`DepthDecoder.head_inputs <depthbins.networks.depth_decoder.DepthDecoder.head_inputs>`), for a step
        that runs the heads itself (:mod:`depthbins.staging`)."""
        return self.decoder.head_inputs(self.encoder(image), scales)


class PoseNet(nn.Module):
    """Separate pose network on frame pairs (Monodepth2's "separate_resnet" pose model).

    ``forward(first, second)`` takes the pair **in temporal order** and returns the first predicted
    motion as ``(axisangle, translation)`` each ``(B, 1, 3)``. :meth:`relative_pose` builds
    ``cam_T_cam`` for a frame offset, inverting for negative offsets.
    """

    def __init__(self, num_layers: int = 18, pretrained: bool = True, weights_path: str | None = None, num_frames_to_predict_for: int = 2,
                 translation_scale: float = 1.0):
        super().__init__()
        if not translation_scale > 0:
            raise ValueError(f"model.pose_net.translation_scale must be positive, got {translation_scale}")
        self.encoder = ResnetEncoder(num_layers, pretrained, 2, weights_path)
        self.decoder = PoseDecoder(self.encoder.num_ch_enc, 1, num_frames_to_predict_for)
        self.translation_scale = float(translation_scale)

    def forward(self, first: Tensor, second: Tensor) -> tuple[Tensor, Tensor]:
        axisangle, translation = self.decoder([self.encoder(torch.cat([first, second], 1))])
        if self.translation_scale != 1.0:
            translation = translation * self.translation_scale
        return axisangle[:, 0], translation[:, 0]

    def relative_pose(self, target: Tensor, source: Tensor, offset: int) -> Tensor:
        """``cam_T_cam[0, offset]`` ``(B, 4, 4)``: target-camera points → source camera."""
        if offset == 0:
            raise ValueError("offset 0 is the target frame itself")
        pair = (source, target) if offset < 0 else (target, source)
        axisangle, translation = self(*pair)
        return _transform(axisangle, translation, offset < 0)


@float32_region
def _transform(axisangle: Tensor, translation: Tensor, invert: bool) -> Tensor:
    """The 4×4 transform of the pose parameters, in float32 even under mixed precision."""
    return transformation_from_parameters(axisangle, translation, invert=invert)
