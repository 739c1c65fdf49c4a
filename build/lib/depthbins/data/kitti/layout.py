"""Paths of the KITTI raw layout.

``folder`` is the split files' first column, ``<date>/<date>_drive_<id>_sync``; ``side`` is ``l``
(camera 2, ``image_02``) or ``r`` (camera 3, ``image_03``).
"""

from __future__ import annotations

from pathlib import Path

SIDE_TO_CAMERA = {"l": 2, "r": 3, "2": 2, "3": 3}
OTHER_SIDE = {"l": "r", "r": "l"}


def camera_of(side: str) -> int:
    try:
        return SIDE_TO_CAMERA[side]
    except KeyError:
        raise ValueError(f"side must be 'l' or 'r', got {side!r}") from None


def image_path(root: str | Path, folder: str, frame: int, side: str, ext: str = "jpg") -> Path:
    return Path(root) / folder / f"image_0{camera_of(side)}" / "data" / f"{int(frame):010d}.{ext}"


def velodyne_path(root: str | Path, folder: str, frame: int) -> Path:
    return Path(root) / folder / "velodyne_points" / "data" / f"{int(frame):010d}.bin"


def calib_dir(root: str | Path, folder: str) -> Path:
    """Calibration files live in the date folder: ``<root>/<date>/calib_*.txt``."""
    return Path(root) / folder.split("/")[0]


def drive_folders(root: str | Path) -> list[str]:
    """All ``<date>/<drive>`` folders under a KITTI-layout root, sorted."""
    root = Path(root)
    return sorted(f"{d.parent.name}/{d.name}" for d in root.glob("*/*_sync") if d.is_dir())


def frames_of(root: str | Path, folder: str, side: str, ext: str) -> list[int]:
    """Frame indices present for one camera of a drive, sorted."""
    directory = Path(root) / folder / f"image_0{camera_of(side)}" / "data"
    return sorted(int(p.stem) for p in directory.glob(f"*.{ext}") if p.stem.isdigit())


def frames_needed(frame: int, side: str, offsets, stereo: bool = False) -> list[tuple[str, int, str]]:
    """What one split line reads: ``(what, frame, side)`` for the frame itself, each temporal
    neighbour (``neighbour -1``…) and, with stereo, the other camera's frame (``stereo pair``).
    The data checker and the datasets' existence check both walk this list."""
    out = [("frame" if f == 0 else f"neighbour {f:+d}", int(frame) + int(f), side) for f in offsets]
    if stereo:
        out.append(("stereo pair", int(frame), OTHER_SIDE[side]))
    return out
