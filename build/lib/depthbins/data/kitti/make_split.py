"""Build Monodepth2-format splits from any KITTI-layout root (ground truth: :mod:`.ground_truth`)."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from depthbins.data.errors import DataError
from depthbins.data.kitti.layout import drive_folders, frames_of, velodyne_path
from depthbins.data.kitti.splits import SPLIT_FILES, SplitEntry, write_split_file


def build_split(
    root: str | Path,
    ext: str = "jpg",
    frame_offsets: Sequence[int] = (0, -1, 1),
    test_drives: Sequence[str] = (),
    val_fraction: float = 0.1,
    test_stride: int = 5,
    sides: Sequence[str] = ("l", "r"),
    seed: int = 0,
) -> dict[str, list[SplitEntry]]:
    """Train/val lines are frames of the non-test drives whose neighbours exist (both sides); val is
    a seeded random ``val_fraction`` of them (as eigen_zhou's val). Test lines are every
    ``test_stride``-th left frame of the held-out drives that has a Velodyne scan."""
    root = Path(root)
    folders = drive_folders(root)
    if not folders:
        raise DataError(f"{root}: no <date>/<date>_drive_<id>_sync folders found")
    held = set(test_drives)
    unknown = held - {f.split("/")[1] for f in folders}
    if unknown:
        raise DataError(f"{root}: held-out test drive(s) not found: {sorted(unknown)}")
    trainval, test = [], []
    for folder in folders:
        if folder.split("/")[1] in held:
            for frame in frames_of(root, folder, "l", ext)[::test_stride]:
                if velodyne_path(root, folder, frame).is_file():
                    test.append(SplitEntry(folder, frame, "l"))
            continue
        for side in sides:
            present = set(frames_of(root, folder, side, ext))
            for frame in sorted(present):
                if all(frame + f in present for f in frame_offsets):
                    trainval.append(SplitEntry(folder, frame, side))
    rng = np.random.default_rng(seed)
    order = rng.permutation(len(trainval))
    n_val = int(round(val_fraction * len(trainval)))
    val_idx = set(order[:n_val].tolist())
    train = [e for i, e in enumerate(trainval) if i not in val_idx]
    val = [e for i, e in enumerate(trainval) if i in val_idx]
    return {"train": train, "val": val, "test": test}


def write_split_dir(split_dir: str | Path, split: dict[str, list[SplitEntry]]) -> None:
    split_dir = Path(split_dir)
    split_dir.mkdir(parents=True, exist_ok=True)
    for stage, entries in split.items():
        if entries:
            write_split_file(split_dir / SPLIT_FILES[stage], entries)
