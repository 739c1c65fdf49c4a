"""Verify everything a split needs before training: every problem, with its file, in one report.

Checked — every file the configured run will read: split-line syntax; the frames, temporal
neighbours and (with ``stereo``) the other camera's frames of the train and val lines, and the test
frames; calibration files, keys and values; every image exists, decodes, is not truncated (JPEG
end-of-image / PNG IEND marker) and has the calibration's size; the Velodyne scans of the
validation frames (with ``val_depth_gt``, read at every validation) and of the test frames (to
export the ground truth) exist and are whole (size a multiple of 16 bytes); with ``motion`` (velocity
supervision), every train/val drive's motion (raw: ``oxts/``, odometry: ``poses/<nn>.txt``) is read
and must cover its lines' triplets without a gap (:mod:`depthbins.data.motion`); ``gt_depths.npz`` (if
present) has one map per test line with the right sizes and holds no pickled objects. Images are
decoded in parallel threads (OpenCV releases the GIL). Nothing is ever written.
"""

from __future__ import annotations

from collections.abc import Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from depthbins.data.errors import DataError
from depthbins.data.kitti.calibration import image_size, load_calibration
from depthbins.data.kitti.ground_truth import load_gt_depths
from depthbins.data.kitti.layout import calib_dir, camera_of, frames_needed, image_path, velodyne_path
from depthbins.data.kitti.splits import SPLIT_FILES, SplitEntry, parse_split_lines

_JPEG_START, _JPEG_END = b"\xff\xd8", b"\xff\xd9"
_PNG_START = b"\x89PNG\r\n\x1a\n"
_PNG_END = b"IEND\xaeB`\x82"


@dataclass(frozen=True)
class Problem:
    path: str
    message: str

    def __str__(self) -> str:
        return f"{self.path}: {self.message}"


def _read_split(path: Path, problems: list[Problem]) -> list[tuple[int, SplitEntry]]:
    entries = []
    for number, line in enumerate(path.read_text().splitlines(), 1):
        if not line.strip():
            continue
        try:
            (entry,) = parse_split_lines([line], f"{path}:{number}")
        except DataError as err:
            problems.append(Problem(f"{path}:{number}", str(err).split(": ", 2)[-1]))
            continue
        entries.append((number, entry))
    return entries


def read_image_checked(path: Path) -> tuple[np.ndarray | None, str | None]:
    """``(BGR image, None)``, or ``(None, what is wrong)``: unreadable, empty, truncated (a JPEG
    without its end-of-image marker, a PNG without IEND — OpenCV would decode those with a warning
    and grey rows), or undecodable."""
    try:
        data = np.fromfile(str(path), dtype=np.uint8)
    except OSError as err:
        return None, f"cannot read ({err})"
    if data.size == 0:
        return None, "empty file"
    head, tail = data[:8].tobytes(), data[-16:].tobytes()
    kind = "png" if head.startswith(_PNG_START) else "jpeg" if head.startswith(_JPEG_START) else None
    if kind is None and path.suffix.lower() in (".png", ".jpg", ".jpeg"):  # judged by content, not by name
        return None, f"not a {path.suffix[1:].upper()} image (it starts with {data[:12].tobytes()!r}, not the format's signature)"
    if kind == "jpeg" and _JPEG_END not in tail:
        return None, "truncated JPEG (no end-of-image marker)"
    if kind == "png" and _PNG_END not in tail:
        return None, "truncated PNG (no IEND chunk)"
    img = cv2.imdecode(data, cv2.IMREAD_COLOR)
    if img is None:
        return None, "corrupt image (cannot decode)"
    return img, None


def check_image(path: Path, expected_hw: tuple[int, int] | None) -> str | None:
    """``None`` if the image is fine, else what is wrong."""
    img, problem = read_image_checked(path)
    if problem:
        return problem
    if expected_hw is not None and img.shape[:2] != tuple(expected_hw):
        return f"wrong size {img.shape[1]}x{img.shape[0]}, calibration says {expected_hw[1]}x{expected_hw[0]}"
    return None


def check_dataset(
    root: str | Path,
    split_dir: str | Path,
    frame_offsets: Sequence[int] = (0, -1, 1),
    img_ext: str = "jpg",
    stages: Sequence[str] = ("train", "val", "test"),
    workers: int = 8,
    decode: bool = True,
    val_depth_gt: bool = True,
    stereo: bool = False,
    layout: str = "raw",
    motion: bool = False,
) -> list[Problem]:
    """All problems found; an empty list means the data is ready.

    ``val_depth_gt``, ``stereo`` and ``layout`` are the run's ``data.*`` settings: what training
    will read. The odometry layout (``layout="odometry"``) has no Velodyne ground truth here; its
    sequences' ``calib.txt`` (``P2``/``P3``) and ``poses/<nn>.txt`` (when present) are checked, and
    Monodepth2's ``test_files_<nn>.txt`` lists are checked like the train/val lines."""
    root, split_dir = Path(root), Path(split_dir)
    problems: list[Problem] = []
    if not root.is_dir():
        return [Problem(str(root), "data.root does not exist")]
    if not split_dir.is_dir():
        return [Problem(str(split_dir), "data.split_dir does not exist")]
    images: dict[Path, tuple[int, int] | None] = {}
    velodyne: dict[Path, str] = {}
    calib_ok: dict[str, dict | None] = {}
    test_entries: list[SplitEntry] = []
    if layout == "odometry":
        return problems + _check_odometry(root, split_dir, frame_offsets, img_ext, stages, workers, decode, stereo, motion)
    targets: dict[str, dict[str, list[int]]] = {}  # folder -> split file -> target frames (motion)
    for stage in stages:
        path = split_dir / SPLIT_FILES[stage]
        if not path.is_file():
            if stage != "test":
                problems.append(Problem(str(path), "split file is missing"))
            continue
        entries = _read_split(path, problems)
        offsets = [0] if stage == "test" else list(frame_offsets)
        for number, e in entries:
            date = str(calib_dir(root, e.folder))
            if date not in calib_ok:
                try:
                    calib_ok[date] = load_calibration(date)[0]
                except DataError as err:
                    problems.append(Problem(str(err).split(": ", 1)[0], str(err).split(": ", 1)[-1]))
                    calib_ok[date] = None
            c2c = calib_ok[date]
            for what, frame, side in frames_needed(e.frame, e.side, offsets, stereo and stage != "test"):
                p = image_path(root, e.folder, frame, side, img_ext)
                if not p.is_file():
                    problems.append(Problem(f"{path}:{number}", f"names {e.line()!r} whose {what} {p} is not there"))
                else:
                    images[p] = image_size(c2c, camera_of(side)) if c2c is not None else None
            if stage != "test":
                targets.setdefault(e.folder, {}).setdefault(str(path), []).append(e.frame)
            if stage == "test":
                test_entries.append(e)
                velodyne.setdefault(velodyne_path(root, e.folder, e.frame), "test")
            elif stage == "val" and val_depth_gt and (root / e.folder / "velodyne_points").is_dir():
                velodyne[velodyne_path(root, e.folder, e.frame)] = "val"
    if motion:
        from depthbins.data.kitti.oxts import oxts_trajectory

        problems += _check_motion(lambda folder: oxts_trajectory(root, folder), targets, frame_offsets)
    gt_path = split_dir / "gt_depths.npz"
    for v, stage in sorted(velodyne.items()):
        why = "read at every validation (data.val_depth_gt=true)" if stage == "val" else "needed to export the test ground truth"
        if not v.is_file():
            if stage == "val" or not gt_path.is_file():
                problems.append(Problem(str(v), f"Velodyne file is missing ({why})"))
        elif v.stat().st_size % 16:
            problems.append(Problem(str(v), f"truncated Velodyne file ({v.stat().st_size} bytes is not a multiple of 16; {why})"))
    if decode and images:
        with ThreadPoolExecutor(max(1, workers)) as pool:
            for p, msg in zip(images, pool.map(lambda item: check_image(*item), images.items())):
                if msg:
                    problems.append(Problem(str(p), msg))
    if gt_path.is_file() and test_entries:
        problems += check_gt(gt_path, test_entries, root)
    return problems


def _check_motion(trajectory_of, targets: dict[str, dict[str, list[int]]], offsets) -> list[Problem]:
    """One problem per drive whose motion is missing, unreadable or does not cover its lines."""
    from depthbins.data.motion import check_triplets

    problems = []
    for folder, files in sorted(targets.items()):
        try:
            trajectory = trajectory_of(folder)
            for path, frames in files.items():
                check_triplets(trajectory, frames, offsets, f"the lines of {path} in {folder}")
        except DataError as err:
            where, _, what = str(err).partition(": ")
            problems.append(Problem(where, what + " (data.motion=true: velocity supervision)"))
    return problems


def _check_odometry(root: Path, split_dir: Path, frame_offsets, img_ext: str, stages, workers: int, decode: bool, stereo: bool,
                    motion: bool = False) -> list[Problem]:
    from depthbins.data.kitti.odometry import load_odom_calibration, odom_image_path, poses_path, read_poses, sequence_dir

    problems: list[Problem] = []
    images: dict[Path, None] = {}
    sequences: set[str] = set()
    targets: dict[str, dict[str, list[int]]] = {}
    files = [(split_dir / SPLIT_FILES[s], list(frame_offsets)) for s in stages if s != "test"]
    files += [(p, [0, 1]) for p in sorted(split_dir.glob("test_files_*.txt"))]  # pose evaluation reads pairs
    for path, offsets in files:
        if not path.is_file():
            problems.append(Problem(str(path), "split file is missing"))
            continue
        for number, e in _read_split(path, problems):
            sequences.add(e.folder)
            if "test_files_" not in path.name:
                targets.setdefault(e.folder, {}).setdefault(str(path), []).append(e.frame)
            for what, frame, side in frames_needed(e.frame, e.side, offsets, stereo and "test_files_" not in path.name):
                p = odom_image_path(root, e.folder, frame, side, img_ext)
                if not p.is_file():
                    problems.append(Problem(f"{path}:{number}", f"names {e.line()!r} whose {what} {p} is not there"))
                else:
                    images[p] = None
    for seq in sorted(sequences):
        try:
            load_odom_calibration(str(sequence_dir(root, seq)))
        except DataError as err:
            problems.append(Problem(str(err).split(": ", 1)[0], str(err).split(": ", 1)[-1]))
        if poses_path(root, seq).is_file():
            try:
                read_poses(poses_path(root, seq))
            except DataError as err:
                problems.append(Problem(str(err).split(": ", 1)[0], str(err).split(": ", 1)[-1]))
    if motion:
        from depthbins.data.motion import odometry_trajectory

        problems += _check_motion(lambda folder: odometry_trajectory(root, folder), targets, frame_offsets)
    if decode and images:
        with ThreadPoolExecutor(max(1, workers)) as pool:
            for p, msg in zip(images, pool.map(lambda item: check_image(item, None), images)):
                if msg:
                    problems.append(Problem(str(p), msg))
    return problems


def check_gt(gt_path: Path, entries: Sequence[SplitEntry], root: Path) -> list[Problem]:
    try:
        data = load_gt_depths(gt_path)  # never unpickles anything but arrays
    except DataError as err:
        return [Problem(str(gt_path), str(err).split(": ", 1)[-1])]
    if len(data) != len(entries):
        return [Problem(str(gt_path), f"holds {len(data)} depth maps, test_files.txt has {len(entries)} lines")]
    problems = []
    for i, (gt, e) in enumerate(zip(data, entries)):
        try:
            hw = image_size(load_calibration(str(calib_dir(root, e.folder)))[0], 2)
        except DataError:
            continue
        if np.shape(gt) != hw:
            problems.append(Problem(str(gt_path), f"map {i} ({e.line()}) is {np.shape(gt)}, expected {hw}"))
    return problems
