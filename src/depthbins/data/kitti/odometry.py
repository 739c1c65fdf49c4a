"""The KITTI odometry layout and Monodepth2's ``odom`` split (``data=kitti_odom``).

On disk::

    <root>/sequences/<nn>/image_2/<frame:06d>.png     (camera 2; image_3 for camera 3)
    <root>/sequences/<nn>/calib.txt                   (P0 … P3 and Tr, 12 values each)
    <root>/poses/<nn>.txt                             (ground truth, sequences 00-10: one 3×4
                                                       camera-0-to-world matrix per line)

Split lines are ``<sequence> <frame> <l|r>`` (``9 0 l``), Monodepth2's ``splits/odom`` format
(``train_files.txt``, ``val_files.txt``, ``test_files_09.txt``, ``test_files_10.txt``). The
triplet dataset is :class:`KittiOdomDataset` — KITTI raw's with these paths; its intrinsics are
Monodepth2's averaged K (as its ``KITTIOdomDataset``) or, with ``intrinsics=per_drive``, the
sequence's ``P2``/``P3`` normalised by the image size. There is no depth ground truth here (no
``velodyne_points``/Eigen maps): odometry is for pose evaluation (:mod:`depthbins.metrics.pose`).
"""

from __future__ import annotations

from functools import lru_cache
from pathlib import Path

import numpy as np

from depthbins.data.errors import DataError
from depthbins.data.kitti.calibration import CalibrationError, read_calib_file, require
from depthbins.data.kitti.layout import camera_of
from depthbins.data.kitti.raw_dataset import KittiRawDataset, KittiTestDataset
from depthbins.data.kitti.splits import SplitEntry
from depthbins.geometry.camera import scale_intrinsics

ODOM_CALIB = "calib.txt"


def sequence_dir(root: str | Path, sequence: str | int) -> Path:
    return Path(root) / "sequences" / f"{int(sequence):02d}"


def odom_image_path(root: str | Path, sequence: str | int, frame: int, side: str, ext: str = "png") -> Path:
    return sequence_dir(root, sequence) / f"image_{camera_of(side)}" / f"{int(frame):06d}.{ext}"


def poses_path(root: str | Path, sequence: str | int) -> Path:
    return Path(root) / "poses" / f"{int(sequence):02d}.txt"


def read_poses(path: str | Path) -> np.ndarray:
    """Ground-truth poses ``(M, 4, 4)`` (camera 0 → world, float64); a malformed line names the file
    and line (:func:`depthbins.data.motion.read_pose_lines`)."""
    from depthbins.data.motion import read_pose_lines

    path = Path(path)
    if not path.is_file():
        raise DataError(f"{path}: ground-truth poses are missing (KITTI odometry has them for sequences 00-10)")
    return read_pose_lines(path)


def write_poses(path: str | Path, poses: np.ndarray) -> None:
    """``(M, 4, 4)`` → KITTI's ``poses/<nn>.txt`` (12 values of the top 3×4 per line)."""
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    Path(path).write_text("".join(" ".join(f"{v:.6e}" for v in T[:3].ravel()) + "\n" for T in poses))


@lru_cache(maxsize=32)
def load_odom_calibration(sequence_folder: str) -> dict:
    """``calib.txt`` of a sequence, checked for ``P2``/``P3`` (finite, positive focal lengths)."""
    path = Path(sequence_folder) / ODOM_CALIB
    data = read_calib_file(path)
    require(data, ("P2", "P3"), path, {"P2": 12, "P3": 12})
    for key in ("P2", "P3"):
        P = np.asarray(data[key]).reshape(3, 4)
        if not np.isfinite(P).all() or not (P[0, 0] > 0 and P[1, 1] > 0):
            raise CalibrationError(f"{path}: calibration key {key!r} is not a camera matrix with positive focal lengths")
    return data


class KittiOdomDataset(KittiRawDataset):
    """:class:`~depthbins.data.kitti.raw_dataset.KittiRawDataset` on the odometry layout."""

    def __init__(self, *args, **kwargs):
        kwargs.setdefault("img_ext", "png")
        if kwargs.get("depth_gt_shape"):
            raise ValueError("the odometry layout has no depth ground truth (data.val_depth_gt=false)")
        super().__init__(*args, **kwargs)

    def image_path(self, entry: SplitEntry, frame: int, side: str) -> Path:
        return odom_image_path(self.root, entry.folder, frame, side, self.img_ext)

    def _native_shape(self, entry: SplitEntry, side: str | None = None):
        return None  # odometry's calib.txt has no image size; the decoded image is taken as it is

    def intrinsics_for(self, entry: SplitEntry, flip: bool):
        if self.intrinsics == "averaged":
            return super().intrinsics_for(entry, flip)
        calib = load_odom_calibration(str(sequence_dir(self.root, entry.folder)))
        P = np.asarray(calib[f"P{camera_of(entry.side)}"]).reshape(3, 4)
        height, width = _image_size(self.image_path(entry, entry.frame, entry.side))
        K = np.eye(4, dtype=np.float32)
        K[0, 0], K[0, 2], K[1, 1], K[1, 2] = P[0, 0] / width, P[0, 2] / width, P[1, 1] / height, P[1, 2] / height
        if flip:
            K[0, 2] = 1.0 - K[0, 2]
        Ks, inv_Ks = scale_intrinsics(K, self.width, self.height, self.num_scales)
        return np.stack(Ks), np.stack(inv_Ks)


class KittiOdomTestDataset(KittiTestDataset):
    """Single frames of an odometry split (for prediction; no depth ground truth)."""

    def __getitem__(self, index: int) -> dict:
        from depthbins.data.cache import cached_pyramid
        from depthbins.data.kitti.raw_dataset import _chw

        e = self.entries[index]
        path = odom_image_path(self.root, e.folder, e.frame, e.side, self.img_ext)
        (img,) = cached_pyramid(self.cache, path, [self.size], self.resampler)
        return {"image": _chw(img), "index": index}


@lru_cache(maxsize=64)
def _image_size(path: Path) -> tuple[int, int]:
    import cv2

    img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if img is None:
        raise DataError(f"{path}: cannot decode the image")
    return int(img.shape[0]), int(img.shape[1])


def odom_path_of(root: str | Path, ext: str):
    """``(entry, frame, side) → path`` for the existence checks."""
    return lambda e, frame, side: odom_image_path(root, e.folder, frame, side, ext)
