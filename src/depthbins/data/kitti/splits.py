"""Split files in Monodepth2's format: one ``<date>/<drive> <frame> <l|r>`` per line.

``eigen_zhou`` (39,810 train / 4,424 val triplets) and the Eigen test list (697 frames) are public:
take ``splits/eigen_zhou/{train,val}_files.txt`` and ``splits/eigen/test_files.txt`` from the
Monodepth2 repository (github.com/nianticlabs/monodepth2) and put them in one folder that you pass as
``data.split_dir``.
"""

from __future__ import annotations

import re
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path

from depthbins.data.errors import DataError

SPLIT_FILES = {"train": "train_files.txt", "val": "val_files.txt", "test": "test_files.txt"}


def odom_test_file(sequence: int) -> str:
    """Monodepth2's odometry test list of a sequence, ``test_files_09.txt``."""
    return f"test_files_{int(sequence):02d}.txt"
#: ``<date>/<drive> <frame> <l|r>`` (KITTI raw) or ``<sequence> <frame> <l|r>`` (odometry)
_LINE = re.compile(r"^(\S+)\s+(\d+)\s+([lr])$")


@dataclass(frozen=True)
class SplitEntry:
    """One split line: drive folder, frame index, side (``l``/``r``)."""

    folder: str
    frame: int
    side: str

    def line(self) -> str:
        return f"{self.folder} {self.frame} {self.side}"


def parse_split_lines(lines: Iterable[str], source: str) -> list[SplitEntry]:
    entries = []
    for number, raw in enumerate(lines, 1):
        line = raw.strip()
        if not line:
            continue
        match = _LINE.match(line)
        if not match:
            raise DataError(f"{source}:{number}: expected '<date>/<drive> <frame> <l|r>' (or '<sequence> <frame> <l|r>' for odometry), got {line[:80]!r}")
        entries.append(SplitEntry(match.group(1), int(match.group(2)), match.group(3)))
    if not entries:
        raise DataError(f"{source}: split file has no entries")
    return entries


def read_split_file(path: str | Path) -> list[SplitEntry]:
    path = Path(path)
    if not path.is_file():
        raise DataError(f"{path}: split file is missing (the standard splits are in Monodepth2's repository, github.com/nianticlabs/monodepth2, under splits/)")
    return parse_split_lines(path.read_text().splitlines(), str(path))


def split_path(split_dir: str | Path, stage: str) -> Path:
    return Path(split_dir) / SPLIT_FILES[stage]


def write_split_file(path: str | Path, entries: Sequence[SplitEntry]) -> None:
    Path(path).write_text("".join(e.line() + "\n" for e in entries))
