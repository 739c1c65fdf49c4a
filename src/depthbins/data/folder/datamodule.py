"""``data=folder``: train and validate on your own sequences (:mod:`depthbins.data.folder.layout`).

    depthbins-prepare-video input=drive.mp4 output=/data/mine fps=10 fx=… fy=… cx=… cy=…
    depthbins-train data=folder data.root=/data/mine

Validation has no depth ground truth: its monitored value is the photometric loss
(``val/photometric``), next to a constant-depth predictor's (``val/const_photometric``), which is
what the health guard's "not learning" check compares (:mod:`depthbins.lightning.health`).
"""

from __future__ import annotations

import logging
from collections.abc import Sequence

from depthbins.data.datamodule import KittiDataModule
from depthbins.data.errors import DataError
from depthbins.data.folder.dataset import FolderTripletDataset
from depthbins.data.folder.layout import IMAGE_EXTS, scan_folder, split_entries

log = logging.getLogger("depthbins")


class FolderDataModule(KittiDataModule):
    """Your own footage (``data=folder``): image sequences with their intrinsics, as KITTI-style triplets.

    KITTI's loader options (:class:`~depthbins.data.datamodule.KittiDataModule`) mean the same here.

    Args:
        root: ``<root>/<sequence>/<frame>.{jpg,png}`` with ``cam.txt`` per sequence or ``<root>/intrinsics.yaml``.
        split_dir: optional folder with Monodepth2-style ``train_files.txt`` / ``val_files.txt``
            (``<sequence> <position> l``); without it the split is by sequence.
        val_sequences: sequence names held out for validation; val_fraction: without them, the share
            of sequences (or, with one sequence, of its last frames) held out.
        crop: ``none`` (resize to ``height × width``, K scaled per axis) or ``center`` (first the
            largest centred window of the training aspect, so the pixels keep their shape).
        img_exts: the file endings that count as frames.
        motion: each sequence's ``poses.txt`` or ``speed.csv`` gives every sample the distance the
            camera moved (:mod:`depthbins.data.motion`), for ``supervision=mv``; a sequence without
            either is refused at set-up.
    """

    #: no Eigen test list — the training job skips its test stage
    has_test_split = False

    def __init__(self, root: str, split_dir: str | None = None, val_sequences: Sequence[str] | None = None, val_fraction: float = 0.1,
                 crop: str = "none", img_exts: Sequence[str] = IMAGE_EXTS, stereo: bool = False, **kwargs):
        if stereo:
            raise ValueError("data=folder has one camera: data.stereo must be false")
        kwargs.pop("layout", None)
        kwargs["val_depth_gt"] = False
        super().__init__(root=root, split_dir=split_dir or root, stereo=False, **kwargs)
        self.folder_split_dir = split_dir
        self.val_sequences = list(val_sequences) if val_sequences else None
        self.val_fraction = float(val_fraction)
        self.crop = crop
        self.img_exts = tuple(img_exts)
        self.sequences = None

    def prepare_data(self) -> None:
        pass

    def _scan(self):
        if self.sequences is None:
            self.sequences = scan_folder(self.root, self.img_exts, self.crop, self.width / self.height)
            self._split = split_entries(self.sequences, self.frame_offsets, self.folder_split_dir, self.val_sequences, self.val_fraction)
            log.info("%s", self.summary())
        return self.sequences

    def _folder_dataset(self, entries, is_train: bool, limit: int | None) -> FolderTripletDataset:
        entries = entries[:limit] if limit else entries
        return FolderTripletDataset(
            self.sequences, entries, self.height, self.width, self.frame_offsets, self.num_scales, self.source_scales,
            is_train=is_train, resampler=self.resampler, seed=self.seed, cache_dir=self.cache_dir,
            trajectories=self.trajectories(entries, "the " + ("training" if is_train else "validation") + " targets"),
        )

    def trajectory(self, folder: str):
        from depthbins.data.motion import POSES_FILE, SPEED_FILE, MotionError, folder_trajectory

        seq = self.sequences[folder]
        found = folder_trajectory(seq.frames[0].parent, len(seq.frames))
        if found is None:
            raise MotionError(f"{seq.frames[0].parent}: sequence {folder!r} has neither {POSES_FILE} nor {SPEED_FILE}; velocity supervision "
                              "(supervision=mv) needs one per sequence (depthbins-prepare-video speed=<m/s> writes a constant-speed one)")
        return found

    def setup(self, stage: str | None = None) -> None:
        if self.folder_split_dir and not self.split_dir.is_dir():
            raise DataError(f"data.split_dir={str(self.split_dir)!r} does not exist")
        if stage in ("test", "predict"):
            raise DataError("data=folder has no depth ground truth to test against: evaluate on a split that has one "
                            "(depthbins-eval ckpt_path=… data=kitti data.root=… data.split_dir=…); depthbins-predict writes depth for any images or video")
        self._scan()
        train, val = self._split
        if self.train_set is None and stage in (None, "fit"):
            self.train_set = self._folder_dataset(train, True, self.limit_train)
        if self.val_set is None:
            self.val_set = self._folder_dataset(val, False, self.limit_val)

    def summary(self) -> str:
        """One line on what was found (logged at set-up)."""
        train, val = self._split
        return (f"data=folder: {len(self.sequences)} sequence(s) under {self.root}, {len(train)} training and {len(val)} validation targets")
