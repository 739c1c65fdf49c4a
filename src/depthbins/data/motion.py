"""The vehicle's own motion: how far the camera moved between two frames, in metres.

Velocity supervision (:mod:`depthbins.losses.velocity`, ``supervision=mv``) needs, for every
training triplet, the distance between the target's and each source's camera centre. Where users
have it, and how it is read:

- KITTI raw: ``<drive>/oxts/data/<frame>.txt`` and ``oxts/timestamps.txt``
  (:mod:`depthbins.data.kitti.oxts`: poses by KITTI's own Mercator conversion, the camera's lever
  arm from ``calib_imu_to_velo.txt`` and ``calib_velo_to_cam.txt``);
- KITTI odometry: ``poses/<nn>.txt`` (camera 0 → world) with the camera's offset from ``calib.txt``;
- your own footage (``data=folder``): ``<sequence>/poses.txt`` (KITTI odometry's layout: one 3×4
  camera → world matrix per frame, metres) or ``<sequence>/speed.csv`` (``timestamp,speed`` per
  frame, seconds and m/s; ``depthbins-prepare-video speed=…`` writes one). Poses give the chord
  between the two centres — what the pose network's translation measures; a speed gives the arc
  length (its integral over the timestamps, trapezoidal), the same to well under a per cent for a
  tenth of a second of driving.

A :class:`Trajectory` is one sequence's motion; :func:`check_triplets` refuses a split line whose
frames the motion does not cover or whose triplet crosses a gap in the timestamps, naming the file.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from depthbins.data.errors import DataError

POSES_FILE = "poses.txt"
SPEED_FILE = "speed.csv"
#: a triplet whose frames are further apart in time than this many median frame intervals per
#: frame of offset crosses a gap (a dropped frame or a cut)
GAP_FACTOR = 1.5


class MotionError(DataError):
    """A motion file (OXTS, poses, speed) is missing, malformed, or does not cover a triplet."""


@dataclass
class Trajectory:
    """One sequence's motion, read from ``source`` (the file named in errors).

    Exactly one of ``centres`` — per camera side, ``(N, 3)`` camera centres in metres, frame by frame
    — and ``travelled`` — ``(N,)`` metres along the path since the first frame — is set; ``times``
    ``(N,)`` seconds where the source has timestamps (the gap check reads them)."""

    source: str
    centres: dict[str, np.ndarray] | None = None
    travelled: np.ndarray | None = None
    times: np.ndarray | None = None

    def __post_init__(self):
        if (self.centres is None) == (self.travelled is None):
            raise ValueError("a Trajectory has either camera centres or the distance travelled")

    def __len__(self) -> int:
        return len(self.travelled) if self.travelled is not None else len(next(iter(self.centres.values())))

    def distances(self, frame: int, offsets: Sequence[int], side: str = "l") -> np.ndarray:
        """``(len(offsets),)`` float32 metres between frame ``frame``'s camera and frame
        ``frame + o``'s, for each offset ``o``."""
        idx = np.asarray([int(frame) + int(o) for o in offsets])
        if self.travelled is not None:
            return np.abs(self.travelled[idx] - self.travelled[int(frame)]).astype(np.float32)
        centres = self.centres.get(side, next(iter(self.centres.values())))
        return np.linalg.norm(centres[idx] - centres[int(frame)], axis=-1).astype(np.float32)


def check_triplets(trajectory: Trajectory, frames: Iterable[int], offsets: Sequence[int], what: str) -> None:
    """Raise :class:`MotionError` (naming ``trajectory.source``) when a target ``frame`` of
    ``frames`` or one of its neighbours has no motion record, or when its neighbours are further
    from it in time than ``GAP_FACTOR`` median frame intervals per frame of offset (a dropped frame
    or a cut: the recorded distance would not be that of the images). ``what`` names the lines."""
    frames = sorted({int(f) for f in frames})
    n = len(trajectory)
    uncovered = [f for f in frames if any(not 0 <= f + o < n for o in offsets)]
    if uncovered:
        raise MotionError(f"{trajectory.source}: {n} motion records, but {what} needs frame(s) up to {max(uncovered) + max(offsets)} "
                          f"(first uncovered target: {uncovered[0]})")
    if trajectory.times is None or n < 2:
        return
    step = float(np.median(np.diff(trajectory.times)))
    crossing = [(f, o) for f in frames for o in offsets if o and abs(trajectory.times[f + o] - trajectory.times[f]) > GAP_FACTOR * abs(o) * step]
    if crossing:
        f, o = crossing[0]
        gap = abs(trajectory.times[f + o] - trajectory.times[f])
        raise MotionError(f"{trajectory.source}: {len(crossing)} triplet(s) of {what} cross a gap in the timestamps; e.g. frame {f} and "
                          f"{f + o} are {gap:.3f} s apart where frames are {step:.3f} s apart. Drop those lines from the split.")


def check_times(times: np.ndarray, source: str) -> np.ndarray:
    """``times`` when finite and strictly increasing, else :class:`MotionError` naming the record."""
    bad = np.flatnonzero(~np.isfinite(times))
    if bad.size:
        raise MotionError(f"{source}: timestamp of record {bad[0]} is not a number")
    back = np.flatnonzero(np.diff(times) <= 0)
    if back.size:
        i = int(back[0])
        raise MotionError(f"{source}: timestamps are not increasing: record {i + 1} ({times[i + 1]:.6f} s) does not follow record {i} ({times[i]:.6f} s)")
    return times


def read_pose_lines(path: str | Path) -> np.ndarray:
    """``(N, 4, 4)`` float64 poses from a file of 3×4 matrices, 12 numbers a line (KITTI odometry's
    ``poses/<nn>.txt``); a malformed or non-finite line names the file and line."""
    path = Path(path)
    if not path.is_file():
        raise MotionError(f"{path}: the poses file is missing")
    poses = []
    for number, line in enumerate(path.read_text().splitlines(), 1):
        if not line.strip():
            continue
        try:
            values = np.array([float(v) for v in line.replace(",", " ").split()], dtype=np.float64)
        except ValueError:
            raise MotionError(f"{path}:{number}: expected 12 numbers (a 3×4 matrix), got {line.strip()[:60]!r}") from None
        if values.size != 12 or not np.isfinite(values).all():
            raise MotionError(f"{path}:{number}: expected 12 finite numbers (a 3×4 matrix), got {values.size}" + ("" if values.size != 12 else " with a NaN or Inf"))
        T = np.eye(4)
        T[:3] = values.reshape(3, 4)
        poses.append(T)
    if not poses:
        raise MotionError(f"{path}: no poses")
    return np.stack(poses)


def read_speed_csv(path: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """``(times (N,), speeds (N,))`` from ``timestamp,speed`` rows (seconds, m/s; an optional header
    line), checked: finite, increasing timestamps, speeds ≥ 0."""
    path = Path(path)
    if not path.is_file():
        raise MotionError(f"{path}: the speed file is missing")
    rows = []
    for number, line in enumerate(path.read_text().splitlines(), 1):
        cells = [c.strip() for c in line.split(",")]
        if not line.strip() or (number == 1 and len(cells) == 2 and not any(map(_is_number, cells))):
            continue  # blank, or the header
        if len(cells) != 2 or not all(_is_number(c) for c in cells):
            raise MotionError(f"{path}:{number}: expected 'timestamp,speed' (seconds, m/s), got {line.strip()[:60]!r}")
        t, v = float(cells[0]), float(cells[1])
        if not (np.isfinite(t) and np.isfinite(v)):
            raise MotionError(f"{path}:{number}: timestamp and speed must be finite numbers, got {line.strip()[:60]!r}")
        if v < 0:
            raise MotionError(f"{path}:{number}: a speed is a magnitude (m/s >= 0), got {v:g}")
        rows.append((t, v))
    if not rows:
        raise MotionError(f"{path}: no 'timestamp,speed' rows")
    times, speeds = np.array(rows, dtype=np.float64).T
    return check_times(times, str(path)), speeds


def write_speed_csv(path: str | Path, times: Sequence[float], speeds: Sequence[float]) -> None:
    """Write ``timestamp,speed`` rows with a header (the layout :func:`read_speed_csv` reads)."""
    Path(path).write_text("timestamp,speed\n" + "".join(f"{t:.6f},{v:.6f}\n" for t, v in zip(times, speeds, strict=True)))


def _is_number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def travelled(times: np.ndarray, speeds: np.ndarray) -> np.ndarray:
    """``(N,)`` metres along the path at each timestamp: the trapezoidal integral of the speed."""
    return np.concatenate([[0.0], np.cumsum(0.5 * (speeds[1:] + speeds[:-1]) * np.diff(times))])


def folder_trajectory(sequence_dir: str | Path, frames: int) -> Trajectory | None:
    """A ``data=folder`` sequence's motion from its ``poses.txt`` (preferred) or ``speed.csv``, or
    ``None`` without either. ``frames``: how many frames the sequence has; a file with another count
    of records is refused (which record would belong to which image is then unknown)."""
    sequence_dir = Path(sequence_dir)
    poses, speed = sequence_dir / POSES_FILE, sequence_dir / SPEED_FILE
    if poses.is_file():
        T = read_pose_lines(poses)
        found, trajectory = len(T), Trajectory(str(poses), centres={"l": T[:, :3, 3].copy()})
    elif speed.is_file():
        times, speeds = read_speed_csv(speed)
        found, trajectory = len(times), Trajectory(str(speed), travelled=travelled(times, speeds), times=times)
    else:
        return None
    if found != frames:
        raise MotionError(f"{trajectory.source}: {found} records for the {frames} frames of {sequence_dir.name!r} (one per frame, in the frames' order)")
    return trajectory


def odometry_trajectory(root: str | Path, sequence: str | int) -> Trajectory:
    """A KITTI odometry sequence's camera-2 and camera-3 centres from ``poses/<nn>.txt`` (camera 0 →
    world) and the cameras' offsets in ``calib.txt`` (``x = −P[0, 3] / P[0, 0]``)."""
    from depthbins.data.kitti.odometry import load_odom_calibration, poses_path, sequence_dir

    path = poses_path(root, sequence)
    if not path.is_file():
        raise MotionError(f"{path}: ground-truth poses are missing for sequence {int(sequence):02d} (KITTI odometry has them for 00-10); "
                          "velocity supervision needs them")
    T = read_pose_lines(path)
    calib = load_odom_calibration(str(sequence_dir(root, sequence)))
    centres = {}
    for side, cam in (("l", 2), ("r", 3)):
        P = np.asarray(calib[f"P{cam}"]).reshape(3, 4)
        offset = np.array([-P[0, 3] / P[0, 0], 0.0, 0.0, 1.0])
        centres[side] = (T @ offset)[:, :3]
    return Trajectory(str(path), centres=centres)


def read_gps(path: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """A GPS track: ``(times (N,) seconds, lat_lon_alt (N, 3) degrees, degrees, metres)``.

    - ``.csv``: ``timestamp,lat,lon[,alt]`` rows (seconds; an optional header line);
    - ``.gpx``: every ``<trkpt lat= lon=>`` with its ``<time>`` (ISO 8601) and optional ``<ele>``,
      times in seconds since the first point.

    Timestamps must increase; a missing altitude is 0 (the distance is then the ground distance)."""
    path = Path(path)
    if not path.is_file():
        raise MotionError(f"{path}: the GPS file is missing")
    rows = []
    if path.suffix.lower() == ".gpx":
        import xml.etree.ElementTree as ET

        try:
            points = [e for e in ET.parse(path).iter() if e.tag.rsplit("}", 1)[-1] == "trkpt"]
        except ET.ParseError as err:
            raise MotionError(f"{path}: not a GPX file ({err})") from None
        first = None
        for number, p in enumerate(points, 1):
            child = {c.tag.rsplit("}", 1)[-1]: (c.text or "").strip() for c in p}
            if "time" not in child:
                raise MotionError(f"{path}: track point {number} has no <time>")
            try:
                t = np.datetime64(child["time"].rstrip("Z").split("+")[0], "ns")
                lat, lon, alt = float(p.attrib["lat"]), float(p.attrib["lon"]), float(child.get("ele", 0.0) or 0.0)
            except (KeyError, ValueError) as err:
                raise MotionError(f"{path}: track point {number} is malformed ({err})") from None
            first = t if first is None else first
            rows.append(((t - first).astype(np.int64) / 1e9, lat, lon, alt))
    else:
        for number, line in enumerate(path.read_text().splitlines(), 1):
            cells = [c.strip() for c in line.split(",")]
            if not line.strip() or (number == 1 and not all(map(_is_number, cells))):
                continue
            if len(cells) not in (3, 4) or not all(map(_is_number, cells)):
                raise MotionError(f"{path}:{number}: expected 'timestamp,lat,lon[,alt]' (seconds, degrees, metres), got {line.strip()[:60]!r}")
            values = [float(c) for c in cells] + ([0.0] if len(cells) == 3 else [])
            rows.append(tuple(values))
    if len(rows) < 2:
        raise MotionError(f"{path}: a GPS track needs at least two points, found {len(rows)}")
    data = np.array(rows, dtype=np.float64)
    bad = np.flatnonzero(~np.isfinite(data).all(1))
    if bad.size:
        raise MotionError(f"{path}: point {bad[0] + 1} holds a NaN or Inf")
    return check_times(data[:, 0], str(path)), data[:, 1:]


def gps_centres(frame_times: np.ndarray, gps_times: np.ndarray, lat_lon_alt: np.ndarray, source: str) -> np.ndarray:
    """``(N, 3)`` metres (east, north, up) of the track at each frame time, interpolated linearly
    and projected like KITTI's OXTS (Mercator with the first point's scale); a frame outside the
    track's time span is refused."""
    from depthbins.data.kitti.oxts import mercator

    frame_times = np.asarray(frame_times, dtype=np.float64)
    outside = np.flatnonzero((frame_times < gps_times[0] - 1e-9) | (frame_times > gps_times[-1] + 1e-9))
    if outside.size:
        raise MotionError(f"{source}: the track covers {gps_times[0]:.2f}–{gps_times[-1]:.2f} s, but frame {outside[0]} is at {frame_times[outside[0]]:.2f} s "
                          "(gps_offset= shifts the video against the track)")
    lat, lon, alt = (np.interp(frame_times, gps_times, lat_lon_alt[:, k]) for k in range(3))
    x, y = mercator(lat, lon, np.cos(lat_lon_alt[0, 0] * np.pi / 180.0))
    centres = np.stack([x, y, alt], 1)
    return centres - centres[0]


def write_pose_lines(path: str | Path, centres: np.ndarray) -> None:
    """``poses.txt`` (KITTI odometry's layout) from camera centres with identity rotations: the
    layout velocity supervision reads (it reads only the centres)."""
    lines = []
    for c in np.asarray(centres, dtype=np.float64):
        T = np.eye(4)[:3]
        T[:, 3] = c
        lines.append(" ".join(f"{v:.9e}" for v in T.ravel()))
    Path(path).write_text("\n".join(lines) + "\n")
