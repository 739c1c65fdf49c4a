"""Pinhole intrinsics per pyramid scale.

Monodepth2 stores intrinsics *normalised* by the image size (``fx/W, fy/H, cx/W, cy/H``) and, for
every pyramid scale ``s``, multiplies the first row by ``W // 2**s`` and the second by ``H // 2**s``
(integer division), then takes ``inv_K = pinv(K)`` in float32. :func:`scale_intrinsics` does exactly
that, so K at scale 3 of a 416×128 image uses ``416 // 8 = 52`` and ``128 // 8 = 16``.
"""

from __future__ import annotations

import numpy as np

#: Monodepth2's averaged KITTI intrinsics, normalised by image width/height (4×4, float32).
DEFAULT_NORMALISED_K = np.array(
    [[0.58, 0, 0.5, 0], [0, 1.92, 0.5, 0], [0, 0, 1, 0], [0, 0, 0, 1]], dtype=np.float32
)


def scale_intrinsics(
    normalised_K: np.ndarray, width: int, height: int, num_scales: int = 4
) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """Pixel intrinsics and their pseudo-inverses for every pyramid scale.

    Args:
        normalised_K: ``(4, 4)`` intrinsics normalised by the image size.
        width, height: size of scale 0 in pixels.
        num_scales: number of pyramid levels.

    Returns:
        ``(Ks, inv_Ks)``: lists of ``num_scales`` float32 ``(4, 4)`` arrays.
    """
    normalised_K = np.asarray(normalised_K, dtype=np.float32)
    if normalised_K.shape != (4, 4):
        raise ValueError(f"normalised_K must be 4x4, got shape {normalised_K.shape}")
    Ks, inv_Ks = [], []
    for scale in range(num_scales):
        K = normalised_K.copy()
        K[0, :] *= width // (2**scale)
        K[1, :] *= height // (2**scale)
        Ks.append(K)
        inv_Ks.append(np.linalg.pinv(K).astype(np.float32))
    return Ks, inv_Ks
