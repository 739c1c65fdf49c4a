"""Triplets of your own footage: KITTI raw's sample (:class:`~depthbins.data.kitti.raw_dataset.TripletSample`)
from a :class:`~depthbins.data.folder.layout.FolderSequence` — its frames, its K (scaled to the
training resolution, after the optional centre crop) and, with a distortion in ``intrinsics.yaml``,
its images undistorted to the same K before resizing. With ``data.cache_dir`` the undistorted and
resized pyramid is computed once and cached (the cache key holds the distortion and the crop).
"""

from __future__ import annotations

from collections.abc import Sequence
from functools import lru_cache
from pathlib import Path

import cv2
import numpy as np

from depthbins.data.errors import DataError
from depthbins.data.folder.layout import FolderSequence
from depthbins.data.kitti.raw_dataset import KittiRawDataset
from depthbins.data.kitti.splits import SplitEntry
from depthbins.data.resample import decode_image, reduce_factor, resized_pyramid, wrong_size
from depthbins.geometry.camera import scale_intrinsics


@lru_cache(maxsize=16)
def _undistort_maps(K: tuple, distortion: tuple, height: int, width: int) -> tuple[np.ndarray, np.ndarray]:
    K = np.array(K, dtype=np.float64).reshape(3, 3)
    return cv2.initUndistortRectifyMap(K, np.array(distortion, dtype=np.float64), None, K, (width, height), cv2.CV_16SC2)


def load_folder_pyramid(seq: FolderSequence, path: Path, sizes: Sequence[tuple[int, int]], resampler: str, flip: bool) -> list[np.ndarray]:
    """Decode ``path``, check its size, undistort (when the camera has a distortion), crop, then
    resize to ``sizes`` and flip as KITTI's loader does (:func:`~depthbins.data.resample.resized_pyramid`).
    With ``fast`` a JPEG is decoded at 1/2, 1/4 or 1/8 in libjpeg's DCT domain, as KITTI's frames
    are, where the largest size allows it, the camera has no distortion (undistortion needs the
    native pixels) and the crop falls on whole reduced pixels: the same pixels as ``data=kitti``
    for the same frames, for a fraction of the decode."""
    top, left, h, w = seq.crop
    whole = (top, left, h, w) == (0, 0, *seq.size)
    reduce = 1 if seq.camera.distortion else reduce_factor((h, w), sizes[0], resampler, path.suffix.lstrip("."))
    while reduce > 1 and not whole and any(v % reduce for v in seq.crop):
        reduce //= 2
    img = decode_image(path, reduce)
    size = wrong_size(img, reduce, seq.size)
    if size:
        raise DataError(f"{path}: image is {size}, the other frames of {seq.name!r} are {seq.size[1]}x{seq.size[0]}")
    if seq.camera.distortion:
        maps = _undistort_maps(tuple(seq.camera.K.ravel()), seq.camera.distortion, *seq.size)
        img = cv2.remap(img, *maps, interpolation=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    if not whole:
        img = np.ascontiguousarray(img[top // reduce : (top + h) // reduce, left // reduce : (left + w) // reduce])
    return resized_pyramid(img, sizes, resampler, flip)


def _variant(seq: FolderSequence) -> str:
    """What besides the file and sizes decides the pixels (part of the cache key)."""
    return f"crop={seq.crop}|distortion={seq.camera.distortion}"


class FolderTripletDataset(KittiRawDataset):
    """Args: ``sequences`` (name → :class:`~depthbins.data.folder.layout.FolderSequence`), ``entries`` (``<sequence> <position> l``),
    and KITTI raw's options (no stereo, no depth ground truth)."""

    def __init__(self, sequences: dict[str, FolderSequence], entries: Sequence[SplitEntry], *args, **kwargs):
        if kwargs.get("stereo"):
            raise ValueError("data=folder has one camera: data.stereo must be false")
        if kwargs.get("depth_gt_shape"):
            raise ValueError("data=folder has no depth ground truth: validation uses the photometric loss")
        self.sequences = sequences
        root = next(iter(sequences.values())).frames[0].parent.parent
        super().__init__(root, entries, *args, **kwargs)

    def image_path(self, entry: SplitEntry, frame: int, side: str) -> Path:
        return self.sequences[entry.folder].frames[frame]

    def _native_shape(self, entry: SplitEntry, side: str | None = None):
        return self.sequences[entry.folder].size

    def load_frame(self, entry: SplitEntry, offset: int, sizes, flip: bool, native, side: str | None = None) -> list[np.ndarray]:
        seq = self.sequences[entry.folder]
        path = self.image_path(entry, entry.frame + offset, "l")
        if self.cache is None or list(sizes) != self.sizes[: len(sizes)]:
            return load_folder_pyramid(seq, path, sizes, self.resampler, flip)
        compute = lambda: load_folder_pyramid(seq, path, self.sizes, self.resampler, flip)  # noqa: E731  (the full pyramid serves targets and sources)
        return self.cache.get(path, self.sizes, f"{self.resampler}|{_variant(seq)}", flip, compute)[: len(sizes)]

    def intrinsics_for(self, entry: SplitEntry, flip: bool) -> tuple[np.ndarray, np.ndarray]:
        K = self.sequences[entry.folder].normalised_K()
        if flip:
            K[0, 2] = 1.0 - K[0, 2]
        Ks, inv_Ks = scale_intrinsics(K, self.width, self.height, self.num_scales)
        return np.stack(Ks), np.stack(inv_Ks)

