"""Camera, pose and view-synthesis geometry, with Monodepth2's numerics."""

from depthbins.geometry.camera import DEFAULT_NORMALISED_K, scale_intrinsics
from depthbins.geometry.disparity import DEFAULT_DEPTH_RANGE, DepthRange, disp_to_depth, depth_to_disp
from depthbins.geometry.pose import transformation_from_parameters
from depthbins.geometry.view_synthesis import backproject, pixel_rays, project, synthesize, warp

__all__ = [
    "DEFAULT_NORMALISED_K",
    "scale_intrinsics",
    "DEFAULT_DEPTH_RANGE",
    "DepthRange",
    "disp_to_depth",
    "depth_to_disp",
    "transformation_from_parameters",
    "backproject",
    "pixel_rays",
    "project",
    "synthesize",
    "warp",
]
