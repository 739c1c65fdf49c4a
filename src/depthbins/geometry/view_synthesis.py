"""View synthesis φ(I_t', d_t, T_t→t', K) → I_t'→t (paper Sec. 3.1), with Monodepth2's numerics.

Three steps, each a function:

1. :func:`backproject` — depth ``(B, 1, H, W)`` → camera points ``(B, H, W, 3)``, using per-pixel rays
   from :func:`pixel_rays` (kornia's ``unproject_meshgrid``/``depth_to_3d_v2``; the rays depend only on
   K and are computed once per step and reused for every scale and source frame — Monodepth2 rebuilds
   them per frame and scale; the values agree to float32 round-off).
2. :func:`project` — points → sampling grid ``(B, H, W, 2)`` in ``[-1, 1]``. Written by hand, because
   Monodepth2's convention differs from kornia's: it divides by ``z + 1e-7`` (kornia masks small ``z``
   instead) and normalises pixel coordinates with ``(x / (W − 1) − 0.5) · 2``.
3. :func:`warp` — ``grid_sample`` with border padding. Monodepth2's grid uses the ``W − 1`` (align-
   corners) normalisation but calls ``grid_sample`` with the modern default ``align_corners=False``, so
   even an identity warp is off by up to half a pixel at the borders. That is the default here (it is
   what published re-runs on current torch used); ``align_corners=True`` is the consistent option.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from kornia.geometry.depth import unproject_meshgrid
from torch import Tensor

from depthbins.compiling import compiled as compiled_form

#: Monodepth2's epsilon in the perspective division.
PROJECTION_EPS = 1e-7


def pixel_rays(K: Tensor, height: int, width: int) -> Tensor:
    """Back-projected rays ``K⁻¹ [u, v, 1]ᵀ`` for every pixel.

    Args:
        K: ``(B, 3, 3)`` or ``(B, 4, 4)`` pixel intrinsics at the resolution ``height × width``.

    Returns:
        ``(B, H, W, 3)`` rays with ``z = 1``.
    """
    return unproject_meshgrid(height, width, K[:, :3, :3], normalize_points=False, device=K.device, dtype=K.dtype)


def backproject(depth: Tensor, rays: Tensor) -> Tensor:
    """Depth ``(B, 1, H, W)`` and rays ``(B, H, W, 3)`` → camera points ``(B, H, W, 3)``."""
    if depth.dim() != 4 or depth.shape[1] != 1:
        raise ValueError(f"depth must be (B, 1, H, W), got {tuple(depth.shape)}")
    if rays.shape[:3] != (depth.shape[0], depth.shape[2], depth.shape[3]):
        raise ValueError(f"rays {tuple(rays.shape)} do not match depth {tuple(depth.shape)}")
    # kornia's depth_to_3d_v2 with a precomputed grid is exactly rays * depth; its camera-matrix
    # argument is unused once the grid is given, so the product is taken directly.
    return rays * depth[:, 0, :, :, None]


def project(points: Tensor, K: Tensor, T: Tensor, eps: float = PROJECTION_EPS) -> Tensor:
    """Camera points of the target frame → normalised sampling grid in one or several source frames.

    Computes ``π(K · T · X)`` like Monodepth2's ``Project3D``: ``P = (K T)[:3]``, ``p = P [X; 1]``,
    ``(x, y) = p[:2] / (p[2] + eps)``, then ``(x / (W − 1) − 0.5) · 2`` and likewise for ``y``.

    Args:
        points: ``(B, H, W, 3)`` points in the target camera.
        K: ``(B, 4, 4)`` pixel intrinsics.
        T: ``(B, 4, 4)`` or ``(B, S, 4, 4)`` transforms target camera → source camera(s) (``cam_T_cam``).

    Returns:
        ``(B, H, W, 2)`` (or ``(B, S, H, W, 2)`` for ``S`` sources) grids for ``grid_sample``.
    """
    B, H, W, _ = points.shape
    single = T.dim() == 3
    if single:
        T = T.unsqueeze(1)
    S = T.shape[1]
    P = torch.matmul(K.unsqueeze(1), T)[:, :, :3, :]  # (B, S, 3, 4)
    # every source's rotation side by side, (B, 3, 3S), and one product per image: the points times
    # S separate (3, 3) matrices took twice as long on the CPU (a batched product of inner dimension 3)
    rotations = P[..., :3].permute(0, 3, 1, 2).reshape(B, 3, S * 3)
    cam = torch.baddbmm(P[..., 3].reshape(B, 1, S * 3), points.reshape(B, H * W, 3), rotations).view(B, H * W, S, 3)
    pix = cam[..., :2] / (cam[..., 2:3] + eps)
    size = torch.tensor([W - 1, H - 1], dtype=pix.dtype, device=pix.device)
    grid = ((pix / size - 0.5) * 2).transpose(1, 2).contiguous().view(B, S, H, W, 2)
    return grid[:, 0] if single else grid


def warp(source: Tensor, grid: Tensor, align_corners: bool = False) -> Tensor:
    """Sample ``source (B, C, H, W)`` at ``grid (B, H', W', 2)`` (bilinear, border padding)."""
    return F.grid_sample(source, grid, mode="bilinear", padding_mode="border", align_corners=align_corners)


def synthesize(sources: Tensor, depth: Tensor, T: Tensor, K: Tensor, rays: Tensor, align_corners: bool = False) -> Tensor:
    """Reconstruct the target from ``S`` source frames: ``I_{t'→t}`` for every ``t'`` at once.

    Args:
        sources: ``(B, S, C, H, W)`` source images.
        depth: ``(B, 1, H, W)`` target depth.
        T: ``(B, S, 4, 4)`` target → source transforms.
        K: ``(B, 4, 4)`` intrinsics at this resolution; ``rays`` ``(B, H, W, 3)`` from :func:`pixel_rays`.

    Returns:
        ``(B, S, C, H, W)`` warped sources.
    """
    B, S, C, H, W = sources.shape
    grid = project(backproject(depth, rays), K, T)
    warped = warp(sources.reshape(B * S, C, H, W), grid.reshape(B * S, H, W, 2), align_corners)
    return warped.view(B, S, C, H, W)


def sanitize_grid(grid: Tensor) -> tuple[Tensor, Tensor]:
    """Replace NaN/Inf in a sampling grid by 2 (outside ``[-1, 1]``: border padding) and say whether
    there were any, as a 0-d bool tensor (no host synchronisation).

    ``grid_sample``'s CPU backward segfaults on a NaN grid; a diverging depth or pose produces one.
    A finite grid passes unchanged (bit for bit), so this costs one pass over the grid and changes no
    number of a healthy run. The flag feeds :mod:`depthbins.lightning.guard`.
    """
    finite = torch.isfinite(grid)
    return torch.where(finite, grid, torch.full_like(grid, 2.0)), ~finite.all()


def checked_grid(depth: Tensor, rays: Tensor, K: Tensor, T: Tensor) -> tuple[Tensor, Tensor]:
    """``sanitize_grid(project(backproject(depth, rays), K, T))``: ``(grid (B, S, H, W, 2), nonfinite)``."""
    return sanitize_grid(project(backproject(depth, rays), K, T))


def synthesize_checked(sources: Tensor, depth: Tensor, T: Tensor, K: Tensor, rays: Tensor, align_corners: bool = False,
                       compiled: bool = False) -> tuple[Tensor, Tensor]:
    """:func:`synthesize` with a sanitised grid: ``(warped (B, S, C, H, W), grid_nonfinite (0-d bool))``.
    ``compiled``: the grid's arithmetic through ``torch.compile`` (:mod:`depthbins.compiling`)."""
    B, S, C, H, W = sources.shape
    grid, nonfinite = (compiled_form(checked_grid) if compiled else checked_grid)(depth, rays, K, T)
    warped = warp(sources.reshape(B * S, C, H, W), grid.reshape(B * S, H, W, 2), align_corners)
    return warped.view(B, S, C, H, W), nonfinite
