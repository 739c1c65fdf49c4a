"""Image decoding and the resize pyramid.

``exact`` (default): Monodepth2's chain of PIL LANCZOS resizes — scale 0 from the native image,
scale s from scale s − 1 — after decoding with OpenCV (bit-identical to PIL's decoder). Published
numbers were trained on these pixels.

``fast``: OpenCV ``INTER_AREA`` straight from the native image for every scale, with JPEGs decoded
at reduced size by libjpeg's DCT scaling when the image is at least twice the target (``IMREAD_REDUCED_COLOR_2``).
Differs from ``exact`` by a few grey levels (``make bench`` prints the figures).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import cv2
import numpy as np
from PIL import Image

from depthbins.data.errors import DataError

RESAMPLERS = ("exact", "fast")


def decode_image(path: str | Path, reduce: int = 1) -> np.ndarray:
    """Read an image as RGB ``(H, W, 3)`` uint8; ``reduce`` ∈ {1, 2, 4, 8} decodes JPEGs at 1/reduce."""
    flag = {1: cv2.IMREAD_COLOR, 2: cv2.IMREAD_REDUCED_COLOR_2, 4: cv2.IMREAD_REDUCED_COLOR_4, 8: cv2.IMREAD_REDUCED_COLOR_8}[reduce]
    data = np.fromfile(str(path), dtype=np.uint8) if Path(path).is_file() else None
    if data is None:
        raise DataError(f"{path}: image is missing")
    img = cv2.imdecode(data, flag) if data.size else None
    if img is None:
        raise DataError(f"{path}: cannot decode image (corrupt or not an image)")
    return cv2.cvtColor(img, cv2.COLOR_BGR2RGB)


def exact_pyramid(native: np.ndarray, sizes: Sequence[tuple[int, int]]) -> list[np.ndarray]:
    """Chained PIL LANCZOS resizes to ``sizes`` = [(h0, w0), (h1, w1), …], as Monodepth2."""
    out, current = [], Image.fromarray(native)
    for h, w in sizes:
        current = current.resize((w, h), Image.LANCZOS)
        out.append(np.asarray(current))
    return out


def fast_pyramid(native: np.ndarray, sizes: Sequence[tuple[int, int]]) -> list[np.ndarray]:
    """``INTER_AREA`` from the (possibly reduced-decoded) native image for every size."""
    return [cv2.resize(native, (w, h), interpolation=cv2.INTER_AREA) for h, w in sizes]


def reduce_factor(native_shape: tuple[int, int], target: tuple[int, int], resampler: str, ext: str) -> int:
    """DCT-domain reduction libjpeg can apply before the fast resize (1 = none)."""
    if resampler != "fast" or ext.lower() not in ("jpg", "jpeg"):
        return 1
    factor = 1
    while factor < 8 and native_shape[0] >= 2 * factor * target[0] and native_shape[1] >= 2 * factor * target[1]:
        factor *= 2
    return factor


def load_pyramid(path: str | Path, sizes: Sequence[tuple[int, int]], resampler: str = "exact", flip: bool = False, native_shape: tuple[int, int] | None = None) -> list[np.ndarray]:
    """Decode once and resize once per needed size; ``flip`` mirrors horizontally (before resizing in
    ``exact`` mode, as Monodepth2; after, in ``fast`` mode, which is equivalent for a symmetric filter)."""
    if resampler not in RESAMPLERS:
        raise ValueError(f"data.resampler must be one of {RESAMPLERS}, got {resampler!r}")
    reduce = reduce_factor(native_shape, sizes[0], resampler, Path(path).suffix.lstrip(".")) if native_shape else 1
    native = decode_image(path, reduce)
    size = None if native_shape is None else wrong_size(native, reduce, native_shape)
    if size:
        raise DataError(f"{path}: image is {size}, the calibration says {native_shape[1]}x{native_shape[0]}")
    return resized_pyramid(native, sizes, resampler, flip)


def wrong_size(decoded: np.ndarray, reduce: int, native_shape: tuple[int, int]) -> str | None:
    """``None`` when ``decoded`` (at 1/``reduce``, which libjpeg rounds up) has the size
    ``native_shape = (H, W)``; else its size for an error message (``"620x188 at 1/2 scale"``)."""
    if all(abs(got * reduce - int(n)) < reduce for got, n in zip(decoded.shape[:2], native_shape)):
        return None
    return f"{decoded.shape[1]}x{decoded.shape[0]}" + (f" at 1/{reduce} scale" if reduce > 1 else "")


def resized_pyramid(native: np.ndarray, sizes: Sequence[tuple[int, int]], resampler: str, flip: bool) -> list[np.ndarray]:
    """``native`` resized to ``sizes`` and mirrored with ``flip``: before resizing in ``exact`` mode
    (Monodepth2's order), after it in ``fast`` mode (cheaper; the same for a symmetric filter)."""
    if resampler == "exact":
        return exact_pyramid(np.ascontiguousarray(native[:, ::-1]) if flip else native, sizes)
    out = fast_pyramid(native, sizes)
    return [np.ascontiguousarray(x[:, ::-1]) for x in out] if flip else out
