"""The folder layout of your own footage (``data=folder``) and its train/val split.

On disk::

    <root>/<sequence>/<frame>.{jpg,png}     frames of one sequence, in the order of their names
    <root>/<sequence>/cam.txt               its 3x3 K in pixels (or one <root>/intrinsics.yaml)

A frame is addressed by its *position* in its sequence's name-sorted list (0, 1, …), in split
files too: ``<sequence> <position> l`` per line, Monodepth2's format (``depthbins-prepare-video``
names frames ``000000.jpg, 000001.jpg, …``, so there the position is the number in the name).

Splits, in this order: Monodepth2-style ``train_files.txt`` / ``val_files.txt`` in
``data.split_dir`` when given; else whole sequences (``data.val_sequences``, or the last
``ceil(val_fraction × n)`` sequences by name when there are at least two); else, with a single
sequence, its last ``val_fraction`` of frames (no triplet crosses the cut).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from depthbins.data.errors import DataError
from depthbins.data.folder.intrinsics import Camera, camera_for
from depthbins.data.kitti.splits import SplitEntry, read_split_file, split_path

IMAGE_EXTS = ("jpg", "jpeg", "png")
CROPS = ("none", "center")


@dataclass
class FolderSequence:
    """One sequence: its frames (name order), image size ``(H, W)`` and camera; ``crop`` is the
    ``(top, left, height, width)`` window taken before resizing (the whole image without one)."""

    name: str
    frames: list[Path]
    size: tuple[int, int]
    camera: Camera
    crop: tuple[int, int, int, int]

    def normalised_K(self) -> np.ndarray:
        return self.camera.normalised(self.crop)


def _image_size(path: Path) -> tuple[int, int]:
    """``(H, W)`` from the file header (no decoding); ``DataError`` naming an unreadable file."""
    from PIL import Image, UnidentifiedImageError

    try:
        with Image.open(path) as img:
            width, height = img.size
    except (UnidentifiedImageError, OSError) as err:
        raise DataError(f"{path}: cannot read the image ({err.__class__.__name__}: not an image, or truncated)") from None
    return int(height), int(width)


def centre_crop(size: tuple[int, int], aspect: float) -> tuple[int, int, int, int]:
    """The largest centred ``(top, left, h, w)`` window of ``size = (H, W)`` with ``w / h = aspect``."""
    H, W = size
    if W / H > aspect:
        w = int(round(H * aspect))
        return 0, (W - w) // 2, H, w
    h = int(round(W / aspect))
    return (H - h) // 2, 0, h, W


def scan_folder(root: str | Path, exts: Sequence[str] = IMAGE_EXTS, crop: str = "none", aspect: float | None = None) -> dict[str, FolderSequence]:
    """Every sequence under ``root`` with its frames, size and camera, checked: a sequence's images
    must all have one size (every header is read) and its K must fit it."""
    root = Path(root)
    if crop not in CROPS:
        raise ValueError(f"data.crop must be one of {CROPS}, got {crop!r}")
    if not root.is_dir():
        raise DataError(f"data.root={str(root)!r} does not exist")
    suffixes = {f".{e.lower().lstrip('.')}" for e in exts}
    sequences = {}
    for folder in sorted(p for p in root.iterdir() if p.is_dir() and not p.name.startswith(".")):
        frames = sorted(p for p in folder.iterdir() if p.suffix.lower() in suffixes and p.is_file())
        if not frames:
            continue
        sizes: dict[tuple[int, int], Path] = {}
        for frame in frames:
            sizes.setdefault(_image_size(frame), frame)
        if len(sizes) > 1:
            shown = ", ".join(f"{w}x{h} ({p.name})" for (h, w), p in list(sizes.items())[:4])
            raise DataError(f"{folder}: the images of one sequence must all have one size, found {len(sizes)}: {shown}")
        (size,) = sizes
        camera = camera_for(root, folder.name, *size)
        window = centre_crop(size, aspect) if crop == "center" and aspect else (0, 0, *size)
        sequences[folder.name] = FolderSequence(folder.name, frames, size, camera, window)
    if not sequences:
        raise DataError(f"data.root={str(root)!r} holds no sequence folders with {'/'.join(sorted(s.lstrip('.') for s in suffixes))} images "
                        "(expected <root>/<sequence>/<frame>.jpg; depthbins-prepare-video makes them from a video)")
    return sequences


def targets(n: int, offsets: Sequence[int], start: int = 0, stop: int | None = None) -> range:
    """Positions in ``[start, stop)`` whose every neighbour ``i + offset`` also lies in it."""
    stop = n if stop is None else stop
    return range(start - min(offsets), stop - max(offsets))


def _check_long_enough(seq: FolderSequence, offsets: Sequence[int]) -> None:
    span = max(offsets) - min(offsets) + 1
    if len(seq.frames) < span:
        raise DataError(f"{seq.frames[0].parent}: {len(seq.frames)} frame(s), but data.frame_offsets={list(offsets)} need at least {span} in a sequence")


def split_entries(sequences: dict[str, FolderSequence], offsets: Sequence[int], split_dir: str | Path | None = None,
                  val_sequences: Sequence[str] | None = None, val_fraction: float = 0.1) -> tuple[list[SplitEntry], list[SplitEntry]]:
    """``(train, val)`` split lines (see the module docstring for the rules)."""
    offsets = [int(o) for o in offsets]
    if split_dir:
        return tuple(_read_split(sequences, offsets, split_path(split_dir, stage)) for stage in ("train", "val"))  # type: ignore[return-value]
    for seq in sequences.values():
        _check_long_enough(seq, offsets)

    def lines(names, start=0, stop=None):
        return [SplitEntry(n, i, "l") for n in names for i in targets(len(sequences[n].frames), offsets, start, stop if stop is not None else len(sequences[n].frames))]

    names = list(sequences)
    if val_sequences:
        unknown = [s for s in val_sequences if s not in sequences]
        if unknown:
            raise DataError(f"data.val_sequences names {unknown} that are not sequences of the data (there are: {names[:10]}{' …' if len(names) > 10 else ''})")
        val = [n for n in names if n in set(val_sequences)]
        train = [n for n in names if n not in set(val_sequences)]
        if not train:
            raise DataError("data.val_sequences holds every sequence: none is left to train on")
        return lines(train), lines(val)
    if not 0 < val_fraction < 1:
        raise ValueError(f"data.val_fraction must lie in (0, 1) when data.val_sequences is not given, got {val_fraction}")
    if len(names) >= 2:
        k = min(len(names) - 1, max(1, math.ceil(val_fraction * len(names))))
        return lines(names[:-k]), lines(names[-k:])
    (name,) = names
    n = len(sequences[name].frames)
    cut = n - max(1, math.ceil(val_fraction * n))
    train, val = lines(names, 0, cut), lines(names, cut, n)
    if not train or not val:
        raise DataError(f"{sequences[name].frames[0].parent}: {n} frames are too few to hold out {val_fraction:.0%} of them for validation "
                        f"with data.frame_offsets={offsets}; add frames, or give another sequence for validation")
    return train, val


def _read_split(sequences: dict[str, FolderSequence], offsets: list[int], path: Path) -> list[SplitEntry]:
    entries = read_split_file(path)
    for number, e in enumerate(entries, 1):
        seq = sequences.get(e.folder)
        if seq is None:
            raise DataError(f"{path}:{number}: names sequence {e.folder!r}, which is not a folder of images under the data root")
        if e.side != "l":
            raise DataError(f"{path}:{number}: side {e.side!r}: data=folder has one camera (write 'l')")
        bad = [e.frame + o for o in offsets if not 0 <= e.frame + o < len(seq.frames)]
        if bad:
            raise DataError(f"{path}:{number}: {e.line()!r} needs frame position(s) {bad} of {e.folder!r}, which has {len(seq.frames)} frames (0-{len(seq.frames) - 1})")
    return entries
