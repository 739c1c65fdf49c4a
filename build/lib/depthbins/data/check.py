"""Verify everything a split needs before training: every problem, with its file, in one report.

Checked: split-line syntax; frames and neighbours that are absent; calibration files and keys;
every image exists, decodes, is not truncated (JPEG end-of-image / PNG IEND marker) and has the
calibration's size; Velodyne files of the test split exist and are whole (size a multiple of 16
bytes); ``gt_depths.npz`` (if present) has one map per test line with the right sizes. Images are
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
from depthbins.data.kitti.layout import calib_dir, camera_of, image_path, velodyne_path
from depthbins.data.kitti.splits import SPLIT_FILES, SplitEntry, parse_split_lines

_JPEG_END = b"\xff\xd9"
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
    suffix = path.suffix.lower()
    tail = data[-16:].tobytes()
    if suffix in (".jpg", ".jpeg") and _JPEG_END not in tail:
        return None, "truncated JPEG (no end-of-image marker)"
    if suffix == ".png" and _PNG_END not in tail:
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
) -> list[Problem]:
    """All problems found; an empty list means the data is ready."""
    root, split_dir = Path(root), Path(split_dir)
    problems: list[Problem] = []
    if not root.is_dir():
        return [Problem(str(root), "data.root does not exist")]
    if not split_dir.is_dir():
        return [Problem(str(split_dir), "data.split_dir does not exist")]
    images: dict[Path, tuple[int, int] | None] = {}
    velodyne: set[Path] = set()
    calib_ok: dict[str, dict | None] = {}
    test_entries: list[SplitEntry] = []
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
            hw = image_size(c2c, camera_of(e.side)) if c2c is not None else None
            for f in offsets:
                p = image_path(root, e.folder, e.frame + f, e.side, img_ext)
                if not p.is_file():
                    what = "frame" if f == 0 else f"neighbour {f:+d}"
                    problems.append(Problem(f"{path}:{number}", f"names {e.line()!r} whose {what} {p} is not there"))
                else:
                    images[p] = hw
            if stage == "test":
                test_entries.append(e)
                velodyne.add(velodyne_path(root, e.folder, e.frame))
    gt_path = split_dir / "gt_depths.npz"
    for v in sorted(velodyne):
        if not v.is_file():
            if not gt_path.is_file():
                problems.append(Problem(str(v), "Velodyne file is missing (needed to export the test ground truth)"))
        elif v.stat().st_size % 16:
            problems.append(Problem(str(v), f"truncated Velodyne file ({v.stat().st_size} bytes is not a multiple of 16)"))
    if decode and images:
        with ThreadPoolExecutor(max(1, workers)) as pool:
            for p, msg in zip(images, pool.map(lambda item: check_image(*item), images.items())):
                if msg:
                    problems.append(Problem(str(p), msg))
    if gt_path.is_file() and test_entries:
        problems += check_gt(gt_path, test_entries, root)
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
