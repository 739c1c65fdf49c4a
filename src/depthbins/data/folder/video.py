"""``depthbins-prepare-video``: a video (or a folder of videos) → sequence folders of ``data=folder``.

For each video: frames are taken at ``fps`` (by their timestamps; every frame when the video is
slower), optionally resized to ``width`` (K scaled with them), and a frame where the camera did not
move is dropped — its mean absolute grey-level difference to the previous *kept* frame, at a
quarter of the size, is under ``static_threshold`` (a fraction of the 0–255 range), as sc_depth's
frame-index generator drops static frames. Comparing with the last kept frame (not the last read)
means a slow drift still gets kept once it adds up. The kept frames are written as
``<output>/<video stem>/000000.jpg, 000001.jpg, …`` with ``cam.txt`` (the 3x3 K in the written
frames' pixels).

Intrinsics come from ``fx, fy, cx, cy`` in the video's pixels, or from a horizontal field of view
``hfov`` (square pixels, centred principal point). Monocular depth has no scale of its own, but
the geometry of the warping does depend on K: with a guessed field of view the depths are off by
a non-uniform factor, so a warning says so.
"""

from __future__ import annotations

import math
import shutil
import warnings
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from depthbins.data.errors import DataError
from depthbins.data.folder.intrinsics import CAM_TXT, hfov_K, write_cam_txt

VIDEO_EXTS = (".mp4", ".mov", ".avi", ".mkv", ".m4v", ".webm", ".mpg", ".mpeg")


@dataclass
class VideoSummary:
    """What one video gave: frames ``read``, ``sampled`` at the target rate, ``kept`` and
    ``dropped_static``; ``motion``: the kept frames' differences to the previous kept one."""

    video: Path
    sequence: Path
    read: int = 0
    sampled: int = 0
    kept: int = 0
    dropped_static: int = 0
    source_fps: float = 0.0
    size: tuple[int, int] = (0, 0)
    motion: list[float] = field(default_factory=list)

    def line(self) -> str:
        motion = f", motion of kept frames: median {np.median(self.motion):.3f}" if self.motion else ""
        return (f"{self.video.name}: {self.read} frames read ({self.source_fps:.3g} fps), {self.sampled} at the target rate, "
                f"{self.kept} kept, {self.dropped_static} dropped as static → {self.sequence} ({self.size[1]}x{self.size[0]}){motion}")


def videos_in(path: str | Path) -> list[Path]:
    """``path`` itself, or the videos in the folder ``path`` (by name)."""
    path = Path(path)
    if path.is_file():
        return [path]
    if path.is_dir():
        found = sorted(p for p in path.iterdir() if p.suffix.lower() in VIDEO_EXTS and p.is_file())
        if not found:
            raise DataError(f"input={str(path)!r}: a folder without videos ({', '.join(VIDEO_EXTS)})")
        return found
    raise DataError(f"input={str(path)!r} does not exist")


class _OpenVideo:
    """One video opened once: its first frame decoded on opening (so a file OpenCV cannot read
    fails here, naming itself), its ``size`` (rows, columns) and frame rate ``fps`` (0 when the
    container gives none), then :meth:`frames` from the first one on. A context manager."""

    def __init__(self, path: Path):
        self.path = path
        self._cap = cv2.VideoCapture(str(path))
        try:
            if not self._cap.isOpened():
                raise DataError(f"{path}: cannot open the video (not a video, or a codec OpenCV cannot decode)")
            ok, first = self._cap.read()
            if not ok:
                raise DataError(f"{path}: no frame could be decoded (an empty or corrupt video)")
        except BaseException:
            self._cap.release()
            raise
        self._first: np.ndarray | None = first
        self.size: tuple[int, int] = first.shape[:2]
        fps = self._cap.get(cv2.CAP_PROP_FPS)
        self.fps = float(fps) if fps and math.isfinite(fps) and fps > 0 else 0.0

    def frames(self) -> Iterator[tuple[int, np.ndarray]]:
        """``(index, BGR frame)`` in decoding order, once."""
        if self._first is None:
            raise RuntimeError(f"{self.path}: frames() was already read")
        first, self._first = self._first, None
        yield 0, first
        index = 1
        while True:
            ok, frame = self._cap.read()
            if not ok:
                return
            yield index, frame
            index += 1

    def __enter__(self) -> _OpenVideo:
        return self

    def __exit__(self, *exc) -> None:
        self._cap.release()


def motion(a: np.ndarray, b: np.ndarray) -> float:
    """Mean absolute grey-level difference of two small grey images, as a fraction of 255."""
    return float(np.abs(a.astype(np.float32) - b.astype(np.float32)).mean() / 255.0)


def _small_grey(frame: np.ndarray) -> np.ndarray:
    h, w = frame.shape[:2]
    grey = cv2.cvtColor(frame, cv2.COLOR_BGR2GRAY)
    return cv2.resize(grey, (max(1, w // 4), max(1, h // 4)), interpolation=cv2.INTER_AREA)


def prepare_video(video: str | Path, output: str | Path, fps: float = 10.0, K: np.ndarray | None = None, hfov: float | None = None,
                  width: int | None = None, static_threshold: float = 0.01, ext: str = "jpg", force: bool = False,
                  speed: float | None = None, gps: str | Path | None = None, gps_offset: float = 0.0) -> VideoSummary:
    """One video → ``<output>/<stem>/`` (see the module docstring). ``K``: 3x3 in the video's
    pixels; ``hfov``: degrees, when there is no K. ``force``: replace an existing sequence folder
    (refused otherwise: nothing already written is replaced silently). ``speed``: the vehicle's
    constant speed in m/s: writes ``speed.csv`` (each kept frame's time in the video and the speed),
    which velocity supervision (``supervision=mv``) reads for metric depth. ``gps``: a track
    (``.gpx``, or ``.csv`` of ``timestamp,lat,lon[,alt]``; :func:`~depthbins.data.motion.read_gps`)
    whose time 0 is the video's first frame, shifted by ``gps_offset`` seconds (a frame at video time
    ``t`` is at track time ``t + gps_offset``): writes ``poses.txt`` with the camera's positions
    interpolated at each kept frame (identity rotations: only the positions are known)."""
    video, output = Path(video), Path(output)
    if (K is None) == (hfov is None):
        raise ValueError("give the camera either as fx, fy, cx, cy (in the video's pixels) or as hfov (degrees), not both or neither")
    if not fps > 0:
        raise ValueError(f"fps must be positive, got {fps}")
    if not 0 <= static_threshold < 1:
        raise ValueError(f"static_threshold must lie in [0, 1) (a fraction of the grey range), got {static_threshold}")
    if ext not in ("jpg", "png"):
        raise ValueError(f"ext must be jpg or png, got {ext!r}")
    if speed is not None and not (math.isfinite(speed) and speed > 0):
        raise ValueError(f"speed is the vehicle's constant speed in m/s and must be positive, got {speed}")
    if speed is not None and gps is not None:
        raise ValueError("give the motion either as speed= (m/s) or as gps= (a track), not both")
    track = None
    if gps is not None:
        from depthbins.data.motion import read_gps

        track = (str(gps), *read_gps(gps))  # read (and refused) before any frame is written
    if not video.is_file():
        raise DataError(f"{video}: the video does not exist")
    sequence = output / video.stem
    if sequence.exists() and any(sequence.iterdir()) and not force:
        raise FileExistsError(f"{sequence} exists and is not empty; pass force=true to replace it")
    with _OpenVideo(video) as opened:
        return _convert(opened, sequence, fps, K, hfov, width, static_threshold, ext, speed, track, gps_offset)


def _convert(opened: _OpenVideo, sequence: Path, fps: float, K: np.ndarray | None, hfov: float | None, width: int | None,
             static_threshold: float, ext: str, speed: float | None = None, track: tuple | None = None, gps_offset: float = 0.0) -> VideoSummary:
    video = opened.path
    native_h, native_w = opened.size
    size = (int(round(native_h * width / native_w)), int(width)) if width and width != native_w else (native_h, native_w)
    if K is None:
        K = hfov_K(native_w, native_h, float(hfov))
        warnings.warn(f"{video.name}: intrinsics from hfov={hfov}° (square pixels, centred principal point): the depths' geometry depends on "
                      "this guess; give fx, fy, cx, cy from a calibration where you have one", stacklevel=3)
    K = np.array(K, dtype=np.float64).reshape(3, 3).copy()
    if not (K[0, 0] > 0 and K[1, 1] > 0) or not 0 < K[0, 2] < native_w or not 0 < K[1, 2] < native_h:
        raise DataError(f"{video}: the intrinsics (fx={K[0, 0]:g}, fy={K[1, 1]:g}, cx={K[0, 2]:g}, cy={K[1, 2]:g}) do not fit its "
                        f"{native_w}x{native_h} frames (give them in the video's pixels)")
    K[0] *= size[1] / native_w
    K[1] *= size[0] / native_h
    if sequence.exists():
        shutil.rmtree(sequence)  # force=true (checked above)
    summary = VideoSummary(video, sequence, source_fps=opened.fps, size=size)
    rate = summary.source_fps or fps  # a video without a frame rate: every frame
    last_slot, last, times = -1, None, []
    params = [cv2.IMWRITE_JPEG_QUALITY, 95] if ext == "jpg" else []
    sequence.mkdir(parents=True, exist_ok=True)
    try:
        for index, frame in opened.frames():
            summary.read += 1
            slot = math.floor(index / rate * fps + 1e-6)  # the first frame at or after each 1/fps tick
            if slot <= last_slot:
                continue
            last_slot = slot
            summary.sampled += 1
            if frame.shape[:2] != size:
                frame = cv2.resize(frame, (size[1], size[0]), interpolation=cv2.INTER_AREA)
            small = _small_grey(frame)
            if last is not None:
                moved = motion(small, last)
                if moved < static_threshold:
                    summary.dropped_static += 1
                    continue
                summary.motion.append(moved)
            last = small
            path = sequence / f"{summary.kept:06d}.{ext}"
            if not cv2.imwrite(str(path), frame, params):
                raise OSError(f"{path}: cannot write the frame")
            summary.kept += 1
            times.append(index / rate)
        write_cam_txt(sequence / CAM_TXT, K)
        if speed is not None:
            from depthbins.data.motion import SPEED_FILE, write_speed_csv

            write_speed_csv(sequence / SPEED_FILE, times, [speed] * len(times))
        if track is not None:
            from depthbins.data.motion import POSES_FILE, gps_centres, write_pose_lines

            source, gps_times, lat_lon_alt = track
            write_pose_lines(sequence / POSES_FILE, gps_centres(np.asarray(times) + gps_offset, gps_times, lat_lon_alt, source))
    except BaseException:
        shutil.rmtree(sequence, ignore_errors=True)  # a half-written sequence would train on a fragment
        raise
    if speed is not None and summary.dropped_static:
        warnings.warn(f"{video.name}: {summary.dropped_static} static frame(s) dropped: with a constant speed, supervision=mv refuses the "
                      "triplets across those gaps (the vehicle was likely stopped); static_threshold=0 keeps every frame", stacklevel=3)
    if summary.kept < 3:
        warnings.warn(f"{video.name}: only {summary.kept} frame(s) kept; training needs at least the span of data.frame_offsets in a sequence "
                      "(lower static_threshold, or raise fps)", stacklevel=3)
    return summary


def prepare_videos(input: str | Path, output: str | Path, **options) -> list[VideoSummary]:
    """:func:`prepare_video` for a video or every video of a folder, one sequence each. Every
    video is opened (and its first frame decoded) before any is converted, and two videos with
    the same stem are refused, so a bad file stops the job before hours of work; each is then
    opened once more to convert it."""
    videos = videos_in(input)
    stems: dict[str, Path] = {}
    for video in videos:
        with _OpenVideo(video):
            pass
        if video.stem in stems:
            raise DataError(f"{video} and {stems[video.stem]} would both become the sequence {video.stem!r}; rename one")
        stems[video.stem] = video
    return [prepare_video(video, output, **options) for video in videos]
