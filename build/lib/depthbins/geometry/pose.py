"""Relative camera pose from the pose network's axis-angle and translation.

Naming: ``T_tgt_from_src`` maps points expressed in the *source* camera to the *target* camera.
The matrix returned by :func:`transformation_from_parameters` for frame offset ``f`` is Monodepth2's
``cam_T_cam[0, f]``: it maps points of the target frame 0 into the source frame ``f``, which is what
:func:`~depthbins.geometry.view_synthesis.project` needs to sample the source image.
"""

from __future__ import annotations

import torch
from kornia.geometry.conversions import axis_angle_to_rotation_matrix
from torch import Tensor


def rotation_from_axis_angle(axis_angle: Tensor) -> Tensor:
    """Axis-angle ``(B, 3)`` → rotation matrix ``(B, 3, 3)`` (Rodrigues).

    kornia's :func:`~kornia.geometry.conversions.axis_angle_to_rotation_matrix` is used: against
    Monodepth2's ``rot_from_axisangle`` (which normalises the axis by ``angle + 1e-7``) it differs by at
    most 1.2e-7 for pose-net-sized angles (1e-5 … 1e-1 rad), i.e. float32 round-off.
    """
    return axis_angle_to_rotation_matrix(axis_angle)


def transformation_from_parameters(axis_angle: Tensor, translation: Tensor, invert: bool = False) -> Tensor:
    """4×4 rigid transform from axis-angle and translation, as Monodepth2.

    Without ``invert`` the transform is ``[R | t]`` (rotate, then translate). With ``invert`` it is the
    inverse ``[Rᵀ | −Rᵀt]``; Monodepth2 uses the inverse for negative frame offsets, because the pose
    net always sees its pair in temporal order (``[I₋₁, I₀]``) and predicts the motion from the first
    image to the second.

    Args:
        axis_angle: ``(B, 3)`` or ``(B, 1, 3)`` rotation vectors (radians).
        translation: ``(B, 3)`` or ``(B, 1, 3)`` translations.
        invert: return the inverse transform.

    Returns:
        ``(B, 4, 4)`` homogeneous transforms.
    """
    axis_angle = axis_angle.reshape(-1, 3)
    t = translation.reshape(-1, 3, 1)
    if axis_angle.shape[0] != t.shape[0]:
        raise ValueError(f"axis_angle and translation batch sizes differ: {axis_angle.shape[0]} vs {t.shape[0]}")
    R = rotation_from_axis_angle(axis_angle)
    if invert:
        R = R.transpose(1, 2)
        t = -torch.matmul(R, t)
    T = torch.zeros(R.shape[0], 4, 4, dtype=R.dtype, device=R.device)
    T[:, :3, :3] = R
    T[:, :3, 3:] = t
    T[:, 3, 3] = 1
    return T
