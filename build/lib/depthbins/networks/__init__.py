"""Depth and pose networks (Monodepth2 architecture, pluggable depth heads)."""

from depthbins.networks.depth_decoder import DepthDecoder
from depthbins.networks.depth_net import DepthNet, PoseNet
from depthbins.networks.pose_decoder import PoseDecoder
from depthbins.networks.resnet_encoder import PretrainedWeightsUnavailable, ResnetEncoder

__all__ = ["DepthDecoder", "DepthNet", "PoseDecoder", "PoseNet", "PretrainedWeightsUnavailable", "ResnetEncoder"]
