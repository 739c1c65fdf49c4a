"""Velodyne scans → sparse ground-truth depth maps, as Monodepth2's ``generate_depth_map``.

The published Eigen numbers depend on Monodepth2's details, all reproduced by default:

- ``vel_depth=True`` (what ``export_gt_depth.py`` uses): the depth is the point's Velodyne *forward*
  coordinate ``x``, not its camera ``z``;
- pixel = ``round(u) − 1``, ``round(v) − 1``;
- points behind the Velodyne (``x < 0``) are dropped;
- duplicates: points are written in order (the last one wins), then for every group of points that
  share Monodepth2's non-standard linear index ``row·(W − 1) + col − 1`` — which also merges some
  *different* pixels — the pixel of the group's first point gets the group's minimum depth.

``variant="corrected"`` uses the standard index ``row·W + col``, so each pixel simply gets the
nearest of its own points.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from depthbins.data.errors import DataError
from depthbins.data.kitti.calibration import image_size, load_calibration, velo_to_cam_matrix

VARIANTS = ("monodepth2", "corrected")


def load_velodyne_points(path: str | Path) -> np.ndarray:
    """``(N, 4)`` float32 points ``x, y, z, reflectance``; a file whose size is not a multiple of 16
    bytes is truncated and raises :class:`~depthbins.errors.DataError`."""
    path = Path(path)
    if not path.is_file():
        raise DataError(f"{path}: Velodyne file is missing")
    size = path.stat().st_size
    if size % 16:
        raise DataError(f"{path}: truncated Velodyne file ({size} bytes is not a multiple of 16 = 4 float32 per point)")
    return np.fromfile(path, dtype=np.float32).reshape(-1, 4)


def velodyne_problem(path: str | Path) -> str | None:
    """What :func:`load_velodyne_points` would refuse in ``path`` (missing, empty is fine, truncated),
    from its size alone — so a whole split can be checked before training in milliseconds."""
    path = Path(path)
    if not path.is_file():
        return f"{path}: Velodyne file is missing"
    size = path.stat().st_size
    return f"{path}: truncated Velodyne file ({size} bytes is not a multiple of 16 = 4 float32 per point)" if size % 16 else None


def velo_to_image(cam_to_cam, velo_to_cam, camera: int = 2) -> np.ndarray:
    """3×4 projection ``P_rect · R_rect_00 · T_velo→cam``."""
    R_rect = np.eye(4)
    R_rect[:3, :3] = np.asarray(cam_to_cam["R_rect_00"]).reshape(3, 3)
    P_rect = np.asarray(cam_to_cam[f"P_rect_0{camera}"]).reshape(3, 4)
    return P_rect @ R_rect @ velo_to_cam_matrix(velo_to_cam)


def project_points(points: np.ndarray, P_velo2im: np.ndarray, shape: tuple[int, int], vel_depth: bool = True) -> np.ndarray:
    """Points ``(N, 4)`` → ``(M, 3)`` rows ``(col, row, depth)`` inside the image (Monodepth2's rounding)."""
    velo = points[points[:, 0] >= 0].astype(np.float64)
    velo[:, 3] = 1.0
    im = velo @ P_velo2im.T
    im[:, :2] /= im[:, 2:3]
    if vel_depth:
        im[:, 2] = velo[:, 0]
    im[:, 0] = np.round(im[:, 0]) - 1
    im[:, 1] = np.round(im[:, 1]) - 1
    height, width = shape
    keep = (im[:, 0] >= 0) & (im[:, 1] >= 0) & (im[:, 0] < width) & (im[:, 1] < height)
    return im[keep]


def rasterise(pts: np.ndarray, shape: tuple[int, int], variant: str = "monodepth2") -> np.ndarray:
    """``(col, row, depth)`` rows → depth map ``(H, W)`` float64 (0 = no point)."""
    if variant not in VARIANTS:
        raise ValueError(f"ground-truth variant must be one of {VARIANTS}, got {variant!r}")
    height, width = shape
    depth = np.zeros(shape)
    cols, rows = pts[:, 0].astype(np.int64), pts[:, 1].astype(np.int64)
    if variant == "corrected":
        order = np.argsort(-pts[:, 2], kind="stable")  # far first, so the nearest is written last
        depth[rows[order], cols[order]] = pts[order, 2]
    else:
        depth[rows, cols] = pts[:, 2]  # last write wins, as numpy's fancy assignment
        inds = pts[:, 1] * (width - 1) + pts[:, 0] - 1  # Monodepth2's sub2ind
        uniq, first, inverse, counts = np.unique(inds, return_index=True, return_inverse=True, return_counts=True)
        group_min = np.full(len(uniq), np.inf)
        np.minimum.at(group_min, inverse, pts[:, 2])
        dup = counts > 1
        depth[rows[first[dup]], cols[first[dup]]] = group_min[dup]
    depth[depth < 0] = 0
    return depth


def generate_depth_map(date_dir: str | Path, velo_file: str | Path, camera: int = 2, vel_depth: bool = True, variant: str = "monodepth2") -> np.ndarray:
    """Sparse depth ``(H, W)`` float64 at camera ``camera``'s rectified size (``S_rect_02``, as Monodepth2)."""
    cam_to_cam, velo_to_cam = load_calibration(str(date_dir))
    shape = image_size(cam_to_cam, 2)  # Monodepth2 always takes S_rect_02
    pts = project_points(load_velodyne_points(velo_file), velo_to_image(cam_to_cam, velo_to_cam, camera), shape, vel_depth)
    return rasterise(pts, shape, variant)


def load_improved_depth_png(path: str | Path) -> np.ndarray:
    """KITTI's "improved" ground truth (uint16 PNG, depth · 256; 0 = none) → metres float32."""
    img = cv2.imread(str(path), cv2.IMREAD_ANYDEPTH)
    if img is None:
        raise DataError(f"{path}: cannot read the ground-truth PNG")
    if img.dtype != np.uint16:
        raise DataError(f"{path}: expected a 16-bit depth PNG, got {img.dtype}")
    return img.astype(np.float32) / 256.0
