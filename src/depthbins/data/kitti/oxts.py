"""KITTI raw's GPS/IMU records (``oxts/``) and the cameras' motion they give.

On disk, per drive::

    <date>/<drive>/oxts/data/<frame:010d>.txt   one record: 30 numbers (lat, lon, alt, roll, pitch,
                                                yaw, vn, ve, vf, vl, vu, …, orimode)
    <date>/<drive>/oxts/timestamps.txt          one 'YYYY-MM-DD hh:mm:ss.fffffffff' line per record
    <date>/calib_imu_to_velo.txt                R, T: IMU → Velodyne

**Poses, not integrated speed.** The IMU's pose per frame is KITTI's own conversion
(``devkit/matlab/convertOxtsToPose.m``, as pykitti does): a Mercator projection with the scale
``cos(lat₀)`` of the first record, the altitude as z, ``R = Rz(yaw) Ry(pitch) Rx(roll)``, every pose
expressed relative to the first. The camera's centre follows through the calibration chain
(IMU → Velodyne → camera 0 → rectified → camera 2/3, pykitti's ``T_cam2_imu``), so the distance
between two frames is the chord between the camera's two centres — what the pose network's
translation ``‖t_{0→s}‖`` measures, including the lever arm in a turn. Integrating the forward speed
``vf`` over the timestamps would give the arc length of the IMU's path instead (the same on a
straight road; it needs no calibration, and :mod:`depthbins.data.motion` does it for ``speed.csv``).
"""

from __future__ import annotations

from functools import lru_cache
from pathlib import Path

import numpy as np

from depthbins.data.kitti.calibration import CAM_TO_CAM, VELO_TO_CAM, read_calib_file, require, velo_to_cam_matrix
from depthbins.data.motion import MotionError, Trajectory, check_times

IMU_TO_VELO = "calib_imu_to_velo.txt"
#: the earth radius of KITTI's devkit (``latlonToMercator.m``), metres
EARTH_RADIUS = 6378137.0
FIELDS = ("lat", "lon", "alt", "roll", "pitch", "yaw", "vn", "ve", "vf", "vl", "vu", "ax", "ay", "az", "af", "al", "au",
          "wx", "wy", "wz", "wf", "wl", "wu", "pos_accuracy", "vel_accuracy", "navstat", "numsats", "posmode", "velmode", "orimode")


def oxts_dir(root: str | Path, folder: str) -> Path:
    return Path(root) / folder / "oxts"


def read_record(path: str | Path) -> np.ndarray:
    """One ``oxts/data/*.txt`` record, ``(30,)`` float64; a missing or malformed file, or a NaN in the
    pose fields (lat … yaw), names the file."""
    path = Path(path)
    if not path.is_file():
        raise MotionError(f"{path}: OXTS record is missing")
    try:
        values = np.array([float(v) for v in path.read_text().split()], dtype=np.float64)
    except ValueError:
        raise MotionError(f"{path}: an OXTS record is {len(FIELDS)} numbers on one line") from None
    if values.size != len(FIELDS):
        raise MotionError(f"{path}: {values.size} numbers, an OXTS record has {len(FIELDS)}")
    bad = [FIELDS[i] for i in np.flatnonzero(~np.isfinite(values[:6]))]
    if bad:
        raise MotionError(f"{path}: {', '.join(bad)} not a number (no GPS fix at this frame?)")
    return values


def read_timestamps(path: str | Path) -> np.ndarray:
    """``oxts/timestamps.txt`` → ``(N,)`` float64 seconds since the first line, checked increasing."""
    path = Path(path)
    if not path.is_file():
        raise MotionError(f"{path}: OXTS timestamps are missing")
    lines = [line.strip() for line in path.read_text().splitlines() if line.strip()]
    try:
        stamps = np.array([np.datetime64(line.replace(" ", "T"), "ns") for line in lines])
    except ValueError as error:
        raise MotionError(f"{path}: a timestamp is not 'YYYY-MM-DD hh:mm:ss.fffffffff' ({error})") from None
    if not len(stamps):
        raise MotionError(f"{path}: no timestamps")
    return check_times((stamps - stamps[0]).astype(np.int64) / 1e9, str(path))


def mercator(lat: np.ndarray, lon: np.ndarray, scale: float) -> tuple[np.ndarray, np.ndarray]:
    """KITTI's ``latlonToMercator``: ``(mx, my)`` metres for degrees ``lat``, ``lon``."""
    mx = scale * np.asarray(lon) * np.pi * EARTH_RADIUS / 180.0
    my = scale * EARTH_RADIUS * np.log(np.tan((90.0 + np.asarray(lat)) * np.pi / 360.0))
    return mx, my


def rotation(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """``Rz(yaw) @ Ry(pitch) @ Rx(roll)`` (radians), KITTI's order."""
    cr, sr, cp, sp, cy, sy = np.cos(roll), np.sin(roll), np.cos(pitch), np.sin(pitch), np.cos(yaw), np.sin(yaw)
    Rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    Ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    Rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    return Rz @ Ry @ Rx


def oxts_poses(records: np.ndarray) -> np.ndarray:
    """``(N, 30)`` records → ``(N, 4, 4)`` IMU → world poses, relative to the first (KITTI's
    ``convertOxtsToPose``)."""
    records = np.asarray(records, dtype=np.float64)
    scale = np.cos(records[0, 0] * np.pi / 180.0)
    mx, my = mercator(records[:, 0], records[:, 1], scale)
    poses = np.zeros((len(records), 4, 4))
    for i, r in enumerate(records):
        poses[i, :3, :3] = rotation(*r[3:6])
        poses[i, :3, 3] = mx[i], my[i], r[2]
        poses[i, 3, 3] = 1.0
    return np.linalg.inv(poses[0]) @ poses


def poses_to_records(poses: np.ndarray, lat0: float = 49.0, lon0: float = 8.4, alt0: float = 110.0) -> np.ndarray:
    """The inverse of :func:`oxts_poses` for writing synthetic drives: ``(N, 4, 4)`` IMU → world poses
    (metres, z up) → ``(N, 30)`` records whose conversion gives back ``poses`` relative to the first.
    The first record sits at ``lat0``/``lon0``/``alt0``; velocities are finite differences at 10 Hz
    in the IMU frame; the accuracy and status fields are those of a fix (KITTI's usual values)."""
    poses = np.asarray(poses, dtype=np.float64)
    scale = np.cos(lat0 * np.pi / 180.0)
    mx0, my0 = mercator(lat0, lon0, scale)
    first = poses[0, :3, 3]
    out = np.zeros((len(poses), len(FIELDS)))
    for i, T in enumerate(poses):
        x, y, z = T[:3, 3] - first
        out[i, 1] = (mx0 + x) * 180.0 / (scale * np.pi * EARTH_RADIUS)
        out[i, 0] = np.arctan(np.exp((my0 + y) / (scale * EARTH_RADIUS))) * 360.0 / np.pi - 90.0
        out[i, 2] = alt0 + z
        R = T[:3, :3]
        out[i, 3] = np.arctan2(R[2, 1], R[2, 2])   # roll
        out[i, 4] = -np.arcsin(np.clip(R[2, 0], -1, 1))  # pitch
        out[i, 5] = np.arctan2(R[1, 0], R[0, 0])   # yaw
    velocity = np.gradient(poses[:, :3, 3], axis=0) * 10.0  # world m/s at 10 Hz
    out[:, 6], out[:, 7] = velocity[:, 1], velocity[:, 0]  # north, east
    out[:, 8:11] = np.einsum("nji,nj->ni", poses[:, :3, :3], velocity)  # forward, left, up
    out[:, 23:] = [0.02, 0.02, 4, 10, 4, 4, 6]
    return out


def write_oxts(folder: str | Path, records: np.ndarray, start: np.datetime64 = np.datetime64("2011-09-26T13:02:25.000000000"), hz: float = 10.0) -> None:
    """``oxts/data/<frame>.txt`` and ``oxts/timestamps.txt`` under a drive ``folder``."""
    data = Path(folder) / "oxts" / "data"
    data.mkdir(parents=True, exist_ok=True)
    for i, r in enumerate(records):
        floats = " ".join(repr(float(v)) for v in r[:25])
        ints = " ".join(str(int(v)) for v in r[25:])
        (data / f"{i:010d}.txt").write_text(f"{floats} {ints}\n")
    stamps = [start + np.timedelta64(int(round(i * 1e9 / hz)), "ns") for i in range(len(records))]
    (Path(folder) / "oxts" / "timestamps.txt").write_text("".join(str(s).replace("T", " ") + "\n" for s in stamps))


@lru_cache(maxsize=64)
def camera_from_imu(date_dir: str) -> dict[str, np.ndarray]:
    """``{side: (4, 4)}`` IMU → camera 2 (``l``) / 3 (``r``) transforms of a date folder (pykitti's
    ``T_cam2_imu``): ``calib_imu_to_velo.txt``, ``calib_velo_to_cam.txt`` and ``R_rect_00`` /
    ``P_rect_0x`` of ``calib_cam_to_cam.txt``."""
    date = Path(date_dir)
    imu_to_velo = read_calib_file(date / IMU_TO_VELO) if (date / IMU_TO_VELO).is_file() else None
    if imu_to_velo is None:
        raise MotionError(f"{date / IMU_TO_VELO}: calibration is missing (KITTI raw ships it beside calib_velo_to_cam.txt); "
                          "the camera's motion from the OXTS records needs it")
    require(imu_to_velo, ("R", "T"), date / IMU_TO_VELO, {"R": 9, "T": 3})
    velo_to_cam = read_calib_file(date / VELO_TO_CAM)
    require(velo_to_cam, ("R", "T"), date / VELO_TO_CAM, {"R": 9, "T": 3})
    cam_to_cam = read_calib_file(date / CAM_TO_CAM)
    require(cam_to_cam, ("R_rect_00", "P_rect_02", "P_rect_03"), date / CAM_TO_CAM)
    R_rect = np.eye(4)
    R_rect[:3, :3] = np.asarray(cam_to_cam["R_rect_00"]).reshape(3, 3)
    rect_from_imu = R_rect @ velo_to_cam_matrix(velo_to_cam) @ velo_to_cam_matrix(imu_to_velo)
    out = {}
    for side, cam in (("l", 2), ("r", 3)):
        P = np.asarray(cam_to_cam[f"P_rect_0{cam}"]).reshape(3, 4)
        shift = np.eye(4)
        shift[0, 3] = P[0, 3] / P[0, 0]
        out[side] = shift @ rect_from_imu
    return out


def oxts_trajectory(root: str | Path, folder: str, frames: int | None = None) -> Trajectory:
    """A KITTI raw drive's camera-2 and camera-3 centres (metres, relative to the first record) and
    timestamps. ``frames``: how many records to read (default: as many as there are timestamps); a
    drive without ``oxts/`` is refused naming it."""
    directory = oxts_dir(root, folder)
    if not directory.is_dir():
        raise MotionError(f"{directory}: drive {folder} has no oxts/ (GPS/IMU) folder; velocity supervision (supervision=mv) needs "
                          "KITTI raw's oxts/ for every training drive (the 'sync' download has it; a synthetic tree written before depthbins wrote "
                          "oxts/: make it again with depthbins-synth)")
    times = read_timestamps(directory / "timestamps.txt")
    n = len(times) if frames is None else int(frames)
    if n > len(times):
        raise MotionError(f"{directory / 'timestamps.txt'}: {len(times)} timestamps, but {n} frames are needed")
    records = np.stack([read_record(directory / "data" / f"{i:010d}.txt") for i in range(n)])
    imu = oxts_poses(records)
    from depthbins.data.kitti.layout import calib_dir

    centres = {side: (imu @ np.linalg.inv(T))[:, :3, 3] for side, T in camera_from_imu(str(calib_dir(root, folder))).items()}
    return Trajectory(str(directory), centres=centres, times=times[:n])
