"""KITTI calibration files (``calib_cam_to_cam.txt``, ``calib_velo_to_cam.txt``).

Every line is ``key: values``; numeric values become float64 arrays, others stay strings
(``calib_time``). Unlike Monodepth2's lenient reader, a malformed line, a missing key or an
impossible value (non-finite, a non-positive focal length) raises :class:`CalibrationError` naming
the file, line and key.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from functools import lru_cache
from pathlib import Path

import numpy as np

from depthbins.data.errors import DataError

CAM_TO_CAM = "calib_cam_to_cam.txt"
VELO_TO_CAM = "calib_velo_to_cam.txt"

#: Keys KITTI raw writes for each camera ``xx`` in ``calib_cam_to_cam.txt`` (besides the header).
CAMERA_KEYS = ("S", "K", "D", "R", "T", "S_rect", "R_rect", "P_rect")
CAM_TO_CAM_HEADER = ("calib_time", "corner_dist")
VELO_TO_CAM_KEYS = ("calib_time", "R", "T", "delta_f", "delta_c")

#: What depthbins reads from each file (checked by the data checker and the loaders).
REQUIRED_CAM_TO_CAM = ("R_rect_00", "S_rect_02", "S_rect_03", "P_rect_02", "P_rect_03")
REQUIRED_VELO_TO_CAM = ("R", "T")


class CalibrationError(DataError):
    """A calibration file is missing, malformed or lacks a key."""


def _parse_value(value: str):
    try:
        return np.array([float(v) for v in value.split()], dtype=np.float64)
    except ValueError:
        return value


def read_calib_file(path: str | Path) -> dict[str, np.ndarray | str]:
    """Parse one calibration file into ``{key: array or string}``."""
    path = Path(path)
    if not path.is_file():
        raise CalibrationError(f"{path}: calibration file is missing")
    data: dict[str, np.ndarray | str] = {}
    for number, line in enumerate(path.read_text().splitlines(), 1):
        if not line.strip():
            continue
        if ":" not in line:
            raise CalibrationError(f"{path}:{number}: expected 'key: values', got {line.strip()[:60]!r}")
        key, value = line.split(":", 1)
        data[key.strip()] = _parse_value(value.strip())
    return data


def require(data: Mapping[str, object], keys: Iterable[str], path: str | Path, sizes: Mapping[str, int] | None = None) -> None:
    """Raise :class:`CalibrationError` naming ``path`` and the first missing or mis-sized key."""
    for key in keys:
        if key not in data:
            raise CalibrationError(f"{path}: calibration key {key!r} is missing")
        expected = (sizes or {}).get(key)
        if expected is not None and np.size(data[key]) != expected:
            raise CalibrationError(f"{path}: calibration key {key!r} has {np.size(data[key])} values, expected {expected}")


def check_values(data: Mapping[str, object], keys: Iterable[str], path: str | Path) -> None:
    """Raise :class:`CalibrationError` for a non-finite value, a non-positive focal length of a
    ``P_rect_0x`` or a non-positive image size ``S_rect_0x`` (a zeroed matrix would make the
    intrinsics singular and every warp non-finite, hours into training)."""
    for key in keys:
        values = np.asarray(data[key], dtype=np.float64)
        if not np.isfinite(values).all():
            raise CalibrationError(f"{path}: calibration key {key!r} holds non-finite values")
        if key.startswith("P_rect_"):
            P = values.reshape(3, 4)
            if not (P[0, 0] > 0 and P[1, 1] > 0):
                raise CalibrationError(f"{path}: calibration key {key!r} has focal lengths fx={P[0, 0]:g}, fy={P[1, 1]:g}; both must be positive")
        if key.startswith("S_rect_") and not (values > 0).all():
            raise CalibrationError(f"{path}: calibration key {key!r} gives the image size {values.tolist()}; it must be positive")


_SIZES = {"R_rect_00": 9, "S_rect_02": 2, "S_rect_03": 2, "P_rect_02": 12, "P_rect_03": 12, "R": 9, "T": 3}


@lru_cache(maxsize=64)
def load_calibration(date_dir: str) -> tuple[dict, dict]:
    """``(cam_to_cam, velo_to_cam)`` of a date folder, checked for the keys depthbins reads."""
    c2c_path, v2c_path = Path(date_dir) / CAM_TO_CAM, Path(date_dir) / VELO_TO_CAM
    cam_to_cam = read_calib_file(c2c_path)
    require(cam_to_cam, REQUIRED_CAM_TO_CAM, c2c_path, _SIZES)
    check_values(cam_to_cam, REQUIRED_CAM_TO_CAM, c2c_path)
    velo_to_cam = read_calib_file(v2c_path)
    require(velo_to_cam, REQUIRED_VELO_TO_CAM, v2c_path, _SIZES)
    check_values(velo_to_cam, REQUIRED_VELO_TO_CAM, v2c_path)
    return cam_to_cam, velo_to_cam


def image_size(cam_to_cam: Mapping, camera: int) -> tuple[int, int]:
    """Rectified image ``(height, width)`` of camera 2 or 3 from ``S_rect_0x``."""
    width, height = np.asarray(cam_to_cam[f"S_rect_0{camera}"]).astype(int)
    return int(height), int(width)


def normalised_intrinsics(cam_to_cam: Mapping, camera: int) -> np.ndarray:
    """4×4 intrinsics of ``P_rect_0x`` normalised by ``S_rect_0x`` (the ``per_drive`` option)."""
    P = np.asarray(cam_to_cam[f"P_rect_0{camera}"]).reshape(3, 4)
    height, width = image_size(cam_to_cam, camera)
    K = np.eye(4, dtype=np.float32)
    K[0, 0], K[0, 2] = P[0, 0] / width, P[0, 2] / width
    K[1, 1], K[1, 2] = P[1, 1] / height, P[1, 2] / height
    return K


def velo_to_cam_matrix(velo_to_cam: Mapping) -> np.ndarray:
    """4×4 Velodyne → camera-0 transform from ``R`` and ``T``."""
    M = np.eye(4)
    M[:3, :3] = np.asarray(velo_to_cam["R"]).reshape(3, 3)
    M[:3, 3] = np.asarray(velo_to_cam["T"]).reshape(3)
    return M


def format_values(values) -> str:
    if isinstance(values, str):
        return values
    return " ".join(f"{float(v):.6e}" for v in np.asarray(values).ravel())


def write_calib_file(path: str | Path, data: Mapping[str, object]) -> None:
    """Write ``{key: values}`` in KITTI's format (numbers as ``%.6e``)."""
    lines = [f"{key}: {format_values(value)}" for key, value in data.items()]
    Path(path).write_text("\n".join(lines) + "\n")
