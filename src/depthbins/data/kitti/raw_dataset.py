"""KITTI raw triplets: a target frame, its neighbours, K per scale (Monodepth2's ``KITTIRAWDataset``).

A sample (:class:`TripletSample`) holds uint8 images — four times less to copy between processes
and to the device than float — that the LightningModule converts and jitters on the device.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import TypedDict

import numpy as np
import torch
from torch import Tensor
from torch.utils.data import Dataset

from depthbins.config import frame_offsets_problem
from depthbins.data.cache import PyramidCache, cached_pyramid
from depthbins.data.errors import DataError
from depthbins.data.kitti.calibration import image_size, load_calibration, normalised_intrinsics
from depthbins.data.kitti.layout import OTHER_SIDE, calib_dir, camera_of, frames_needed, image_path, velodyne_path
from depthbins.data.kitti.splits import SplitEntry
from depthbins.data.kitti.velodyne import generate_depth_map
from depthbins.data.resample import load_pyramid
from depthbins.geometry.camera import DEFAULT_NORMALISED_K, scale_intrinsics

INTRINSICS = ("averaged", "per_drive")


class TripletSample(TypedDict, total=False):
    """``target``: per scale ``(3, H/2^s, W/2^s)`` uint8; ``sources``: per source scale ``(S, 3, h, w)``
    uint8 (scale 0 only unless all scales are asked for); ``K``/``inv_K``: ``(num_scales, 4, 4)``;
    ``flip``: bool; ``index``: int; ``depth_gt``: ``(1, h_gt, w_gt)`` float32 when asked for;
    ``stereo_T``: ``(4, 4)`` float32, the fixed target → other-camera transform, with stereo (the
    stereo frame is then the last source); ``distance``: ``(S_t,)`` float32 metres the camera moved
    to each temporal source, with recorded motion (:mod:`depthbins.data.motion`)."""

    target: list[Tensor]
    sources: list[Tensor]
    K: Tensor
    inv_K: Tensor
    flip: Tensor
    index: int
    depth_gt: Tensor
    stereo_T: Tensor
    distance: Tensor


def _chw(img: np.ndarray) -> Tensor:
    return torch.from_numpy(np.ascontiguousarray(img.transpose(2, 0, 1)))


class KittiRawDataset(Dataset):
    """KITTI raw triplets (target and temporal/stereo sources) as Monodepth2's loader yields them.

    Args:
        root: KITTI raw root.
        entries: split lines.
        height, width: training resolution (scale 0).
        frame_offsets: e.g. ``(0, -1, 1)``; 0 first.
        num_scales: pyramid levels for the target (and K).
        source_scales: pyramid levels needed for the sources (``(0,)`` unless ``v1_multiscale``).
        is_train: random horizontal flips (p = 0.5).
        img_ext: ``jpg`` (Monodepth2's converted images) or ``png`` (KITTI's originals).
        resampler: ``exact`` or ``fast`` (:mod:`depthbins.data.resample`).
        intrinsics: ``averaged`` (Monodepth2's K, default) or ``per_drive`` (from ``P_rect_02/03``).
        depth_gt_shape: if set, each sample carries the Velodyne depth map resized (nearest) to this
            ``(H, W)`` — Monodepth2's validation depth (it uses 375×1242).
        stereo: add the other camera's frame as the last source, with Monodepth2's fixed transform
            (:func:`stereo_transform`).
        trajectories: ``{folder: Trajectory}`` of every folder the entries name: each sample then
            carries the recorded ``distance`` to its temporal sources (velocity supervision).
    """

    def __init__(
        self,
        root: str | Path,
        entries: Sequence[SplitEntry],
        height: int = 128,
        width: int = 416,
        frame_offsets: Sequence[int] = (0, -1, 1),
        num_scales: int = 4,
        source_scales: Sequence[int] = (0,),
        is_train: bool = False,
        img_ext: str = "jpg",
        resampler: str = "exact",
        intrinsics: str = "averaged",
        depth_gt_shape: tuple[int, int] | None = None,
        seed: int = 0,
        cache_dir: str | Path | None = None,
        stereo: bool = False,
        trajectories: dict | None = None,
    ):
        if intrinsics not in INTRINSICS:
            raise ValueError(f"data.intrinsics must be one of {INTRINSICS}, got {intrinsics!r}")
        problem = frame_offsets_problem(list(frame_offsets), stereo, sources_needed=False)  # the one rule (depthbins.config)
        if problem:
            raise ValueError(f"data.frame_offsets={list(frame_offsets)!r}: {problem}")
        self.root = Path(root)
        self.entries = list(entries)
        self.height, self.width = int(height), int(width)
        self.frame_offsets = [int(f) for f in frame_offsets]
        self.num_scales = num_scales
        self.source_scales = tuple(source_scales)
        self.is_train = is_train
        self.img_ext = img_ext
        self.resampler = resampler
        self.intrinsics = intrinsics
        self.depth_gt_shape = tuple(depth_gt_shape) if depth_gt_shape else None
        self.sizes = [(self.height // 2**s, self.width // 2**s) for s in range(num_scales)]
        self.seed = int(seed)
        self._averaged = scale_intrinsics(DEFAULT_NORMALISED_K, self.width, self.height, num_scales)
        self.cache = PyramidCache(cache_dir) if cache_dir else None
        self.stereo = bool(stereo)
        self.trajectories = trajectories

    def image_path(self, entry: SplitEntry, frame: int, side: str) -> Path:
        """Where frame ``frame`` of ``side`` of this line's drive is (the KITTI raw layout)."""
        return image_path(self.root, entry.folder, frame, side, self.img_ext)

    def load_frame(self, entry: SplitEntry, offset: int, sizes: list[tuple[int, int]], flip: bool, native: tuple[int, int], side: str | None = None) -> list[np.ndarray]:
        """The resized pyramid of frame ``entry.frame + offset`` at ``sizes`` (a prefix of
        ``sizes``: the chained pyramid's first scales do not depend on the later ones, so with
        a cache the full pyramid is stored once and serves targets and sources alike)."""
        path = self.image_path(entry, entry.frame + offset, side or entry.side)
        if self.cache is None or sizes != self.sizes[: len(sizes)]:
            return load_pyramid(path, sizes, self.resampler, flip, native)
        return cached_pyramid(self.cache, path, self.sizes, self.resampler, flip, native)[: len(sizes)]

    def __len__(self) -> int:
        return len(self.entries)

    def flip_for(self, index: int) -> bool:
        """Horizontal flip (p = 0.5) as a pure function of (seed, epoch, line): ``index`` may be an
        epoch-tagged index ``epoch · len + line`` (see :class:`~depthbins.data.datamodule.EpochSampler`),
        so a resumed run draws the same flips as an uninterrupted one, whatever the workers."""
        if not self.is_train:
            return False
        epoch, line = divmod(int(index), len(self.entries))
        return bool(np.random.default_rng([self.seed, epoch, line]).random() > 0.5)

    def _native_shape(self, entry: SplitEntry, side: str | None = None) -> tuple[int, int] | None:
        cam_to_cam, _ = load_calibration(str(calib_dir(self.root, entry.folder)))
        return image_size(cam_to_cam, camera_of(side or entry.side))

    def intrinsics_for(self, entry: SplitEntry, flip: bool) -> tuple[np.ndarray, np.ndarray]:
        if self.intrinsics == "averaged":
            Ks, inv_Ks = self._averaged  # cx = 0.5: unchanged by a flip
        else:
            cam_to_cam, _ = load_calibration(str(calib_dir(self.root, entry.folder)))
            K = normalised_intrinsics(cam_to_cam, camera_of(entry.side))
            if flip:
                K[0, 2] = 1.0 - K[0, 2]
            Ks, inv_Ks = scale_intrinsics(K, self.width, self.height, self.num_scales)
        return np.stack(Ks), np.stack(inv_Ks)

    def __getitem__(self, index: int) -> TripletSample:
        flip = self.flip_for(index)
        index = int(index) % len(self.entries)
        entry = self.entries[index]
        native = self._native_shape(entry)
        target = self.load_frame(entry, 0, self.sizes, flip, native)
        sources = []
        if len(self.frame_offsets) > 1 or self.stereo:
            src_sizes = [self.sizes[s] for s in self.source_scales]
            per_frame = [self.load_frame(entry, f, src_sizes, flip, native) for f in self.frame_offsets[1:]]
            if self.stereo:  # Monodepth2's "s": the other camera at the same time, flipped alike
                per_frame.append(self.load_frame(entry, 0, src_sizes, flip, self._native_shape(entry, OTHER_SIDE[entry.side]), OTHER_SIDE[entry.side]))
            sources = [torch.stack([_chw(p[k]) for p in per_frame]) for k in range(len(src_sizes))]
        K, inv_K = self.intrinsics_for(entry, flip)
        sample: TripletSample = {
            "target": [_chw(t) for t in target],
            "sources": sources,
            "K": torch.from_numpy(K),
            "inv_K": torch.from_numpy(inv_K),
            "flip": torch.tensor(flip),
            "index": index,
        }
        if self.depth_gt_shape is not None:
            sample["depth_gt"] = torch.from_numpy(self.depth_gt(entry, flip))[None]
        if self.stereo:
            sample["stereo_T"] = torch.from_numpy(stereo_transform(entry.side, flip))
        if self.trajectories is not None:
            sample["distance"] = torch.from_numpy(self.trajectories[entry.folder].distances(entry.frame, self.frame_offsets[1:], entry.side))
        return sample

    def depth_gt(self, entry: SplitEntry, flip: bool = False) -> np.ndarray:
        """Velodyne depth at ``depth_gt_shape`` (nearest resize), float32."""
        import cv2

        velo = velodyne_path(self.root, entry.folder, entry.frame)
        depth = generate_depth_map(calib_dir(self.root, entry.folder), velo, camera_of(entry.side), vel_depth=True)
        h, w = self.depth_gt_shape
        depth = cv2.resize(depth.astype(np.float32), (w, h), interpolation=cv2.INTER_NEAREST)
        return np.ascontiguousarray(depth[:, ::-1]) if flip else depth


class KittiTestDataset(Dataset):
    """Single frames of a test list (no neighbours): ``{"image": (3, H, W) uint8, "index": int}``."""

    def __init__(self, root: str | Path, entries: Sequence[SplitEntry], height: int, width: int, img_ext: str = "jpg", resampler: str = "exact", cache_dir: str | Path | None = None):
        self.root, self.entries = Path(root), list(entries)
        self.size, self.img_ext, self.resampler = (int(height), int(width)), img_ext, resampler
        self.cache = PyramidCache(cache_dir) if cache_dir else None

    def __len__(self) -> int:
        return len(self.entries)

    def __getitem__(self, index: int) -> dict:
        e = self.entries[index]
        path = image_path(self.root, e.folder, e.frame, e.side, self.img_ext)
        cam_to_cam, _ = load_calibration(str(calib_dir(self.root, e.folder)))
        # the calibration's size, as training checks it: a wrongly sized test image is refused, not scored
        (img,) = cached_pyramid(self.cache, path, [self.size], self.resampler, native_shape=image_size(cam_to_cam, camera_of(e.side)))
        return {"image": _chw(img), "index": index}


def stereo_transform(side: str, flip: bool) -> np.ndarray:
    """Monodepth2's ``stereo_T``: identity with ``t_x = side_sign · baseline_sign · 0.1`` —
    ``side_sign`` −1 for the left camera, +1 for the right; ``baseline_sign`` −1 for a flipped
    sample. 0.1 is KITTI's 0.54 m baseline divided by 5.4, which is why stereo-trained models are
    evaluated with ``scale_factor=5.4`` and no median scaling."""
    T = np.eye(4, dtype=np.float32)
    T[0, 3] = (-1 if side == "l" else 1) * (-1 if flip else 1) * 0.1
    return T


def missing_frames(entries: Sequence[SplitEntry], offsets: Sequence[int], path_of, source: str, stereo: bool = False) -> list[tuple[str, str]]:
    """``(where, what)`` for every image a split's lines need that is not there (the one walk the
    datasets and :mod:`depthbins.data.check` share; ``path_of(entry, frame, side)`` gives paths)."""
    missing = []
    for number, e in enumerate(entries, 1):
        for what, frame, side in frames_needed(e.frame, e.side, offsets, stereo):
            p = path_of(e, frame, side)
            if not p.is_file():
                missing.append((f"{source}:{number}", f"names {e.line()!r} whose {what} {p} is not there"))
    return missing


def check_entries_exist(root: str | Path, entries: Sequence[SplitEntry], offsets: Sequence[int], img_ext: str, source: str, stereo: bool = False, path_of=None) -> None:
    """Cheap existence check of every image a split needs; raises one :class:`~depthbins.errors.DataError` listing them."""
    path_of = path_of or (lambda e, frame, side: image_path(root, e.folder, frame, side, img_ext))
    missing = [f"{where}: {what}" for where, what in missing_frames(entries, offsets, path_of, source, stereo)]
    if missing:
        more = f"\n  … and {len(missing) - 20} more" if len(missing) > 20 else ""
        raise DataError(f"{len(missing)} image(s) named by {source} are missing:\n  " + "\n  ".join(missing[:20]) + more + "\nRun depthbins-check-data for a full report.")
