"""LightningDataModule over KITTI raw triplets (train/val) and the Eigen-style test list."""

from __future__ import annotations

from collections.abc import Sequence
from concurrent.futures import Future, ThreadPoolExecutor
from pathlib import Path

import lightning as L
import numpy as np
import torch
from torch.utils.data import DataLoader

from depthbins.data.errors import DataError
from depthbins.data.kitti.ground_truth import load_gt_depths
from depthbins.data.kitti.raw_dataset import KittiRawDataset, KittiTestDataset, check_entries_exist
from depthbins.data.kitti.splits import read_split_file, split_path
from depthbins.data.resample import RESAMPLERS


LAYOUTS = ("raw", "odometry")


class EpochSampler(torch.utils.data.Sampler[int]):
    """Seeded shuffling whose order is a function of (seed, epoch) and whose indices carry the epoch
    (``epoch · n + i``), so the dataset's per-sample randomness is reproducible.

    The epoch is ``epoch_fn()`` (the DataModule passes the trainer's ``current_epoch``) or, without
    one, what Lightning's :meth:`set_epoch` says. The DataModule's ``state_dict`` records the epoch
    the sampler is serving and how many of its samples were consumed, and :meth:`resume_at` skips
    them, so a run resumed mid-epoch continues with the next sample instead of restarting the epoch.

    Under DDP (``torch.distributed`` initialised) each rank takes every ``world``-th index of the same
    permutation, so the DataModule needs no ``DistributedSampler`` (``use_distributed_sampler: false``).
    """

    def __init__(self, n: int, seed: int = 0, shuffle: bool = True, epoch_fn=None):
        self.n, self.seed, self.shuffle = int(n), int(seed), shuffle
        self.epoch = 0
        self.epoch_fn = epoch_fn
        self.start = 0
        self._resume: tuple[int, int] | None = None

    @staticmethod
    def _world() -> tuple[int, int]:
        dist = torch.distributed
        if dist.is_available() and dist.is_initialized():
            return dist.get_world_size(), dist.get_rank()
        return 1, 0

    def set_epoch(self, epoch: int) -> None:
        self.epoch = int(epoch)

    def order(self) -> np.ndarray:
        if not self.shuffle:
            return np.arange(self.n)
        return np.random.default_rng([self.seed, self.epoch]).permutation(self.n)

    def __iter__(self):
        if self.epoch_fn is not None:
            # the trainer's epoch, not set_epoch's: after restoring a checkpoint taken at an epoch's
            # end, Lightning passes set_epoch a counter that is one ahead (the resumed run would
            # shuffle as the epoch after next)
            epoch = self.epoch_fn()
            if epoch is not None:
                self.epoch = int(epoch)
        start, self.start = self.start, 0
        if self._resume is not None:
            epoch, consumed = self._resume
            self._resume = None
            if epoch == self.epoch:
                start = consumed
        world, rank = self._world()
        order = self.order()
        order = order[: len(order) // world * world][rank::world]
        offset = self.epoch * self.n
        for i in order[start:]:
            yield int(i) + offset

    def __len__(self) -> int:
        return self.n // self._world()[0]

    def skip(self, consumed: int) -> None:
        """Start the next iteration after ``consumed`` samples (of this rank) of the current epoch."""
        self.start = int(consumed)

    def resume_at(self, epoch: int, consumed: int) -> None:
        """Skip ``consumed`` samples if the next iteration is of ``epoch`` (else start it whole)."""
        self._resume = (int(epoch), int(consumed))


class KittiDataModule(L.LightningDataModule):
    """KITTI raw (or the synthetic tree, which has the same layout).

    Args:
        root: KITTI raw root; split_dir: folder with ``train_files.txt``, ``val_files.txt`` and
            optionally ``test_files.txt`` + ``gt_depths.npz``.
        height, width: training resolution; frame_offsets: ``[0, -1, 1]``.
        batch_size, num_workers, pin_memory, persistent_workers: the loader's (batch 12 is Monodepth2's default).
        img_ext, resampler (``exact``/``fast``), intrinsics (``averaged``/``per_drive``).
        num_scales: pyramid levels; source_scales: levels needed for the sources.
        val_depth_gt: load Velodyne depth for validation metrics (shape ``depth_gt_shape``).
        limit_train/limit_val: keep only the first N lines (smoke runs).
        seed: flips and shuffling.
        synth: optional ``SynthConfig`` kwargs — generate the synthetic tree at ``root`` on first use.
        cache_dir: optional folder for the resized-image cache (:mod:`depthbins.data.cache`);
            epochs after the first then skip decoding and resizing. ``None``: no cache.
        stereo: add the other camera's frame to every train/val sample (Monodepth2's ``"s"``; S
            and MS training), with its fixed transform ``stereo_T``.
        layout: ``raw`` (KITTI raw, ``<date>/<drive>`` lines) or ``odometry`` (``sequences/<nn>``,
            ``<sequence> <frame> <side>`` lines, :mod:`depthbins.data.kitti.odometry`).
        motion: every train/val sample carries the distance the camera moved to each temporal
            source (:mod:`depthbins.data.motion`; raw: ``oxts/``, odometry: ``poses/<nn>.txt``), for
            velocity supervision (``supervision=mv``). A drive without it is refused at set-up.
    """

    def __init__(
        self,
        root: str,
        split_dir: str,
        height: int = 128,
        width: int = 416,
        frame_offsets: Sequence[int] = (0, -1, 1),
        batch_size: int = 12,
        eval_batch_size: int | None = None,
        num_workers: int = 4,
        pin_memory: bool = True,
        persistent_workers: bool = True,
        img_ext: str = "jpg",
        resampler: str = "exact",
        intrinsics: str = "averaged",
        num_scales: int = 4,
        source_scales: Sequence[int] = (0,),
        val_depth_gt: bool = True,
        depth_gt_shape: Sequence[int] = (375, 1242),
        limit_train: int | None = None,
        limit_val: int | None = None,
        drop_last: bool = True,
        seed: int = 0,
        synth: dict | None = None,
        cache_dir: str | None = None,
        stereo: bool = False,
        layout: str = "raw",
        motion: bool = False,
    ):
        super().__init__()
        if layout not in LAYOUTS:
            raise ValueError(f"data.layout must be one of {LAYOUTS}, got {layout!r}")
        self.layout = layout
        if resampler not in RESAMPLERS:
            raise ValueError(f"data.resampler must be one of {RESAMPLERS}, got {resampler!r}")
        if height % 32 or width % 32:
            raise ValueError(f"data.height and data.width must be divisible by 32, got {height}x{width}")
        from depthbins.config import frame_offsets_problem

        problem = frame_offsets_problem(list(frame_offsets), stereo)
        if problem:
            raise ValueError(f"data.frame_offsets={list(frame_offsets)!r}: {problem}")
        self.stereo = bool(stereo)
        self.motion = bool(motion)
        if self.motion and len(frame_offsets) < 2:
            raise ValueError("data.motion=true needs temporal neighbours (data.frame_offsets=[0, -1, 1]): a stereo-only model predicts no pose")
        self.root, self.split_dir = Path(root), Path(split_dir)
        self.height, self.width = int(height), int(width)
        self.frame_offsets = [int(f) for f in frame_offsets]
        self.batch_size = batch_size
        self.eval_batch_size = eval_batch_size or batch_size
        self.num_workers = num_workers
        self.pin_memory = pin_memory and torch.cuda.is_available()
        self.persistent_workers = persistent_workers and num_workers > 0
        self.img_ext, self.resampler, self.intrinsics = img_ext, resampler, intrinsics
        self.num_scales, self.source_scales = num_scales, tuple(source_scales)
        self.val_depth_gt = val_depth_gt
        self.depth_gt_shape = tuple(depth_gt_shape)
        self.limit_train, self.limit_val = limit_train, limit_val
        self.cache_dir = Path(cache_dir) if cache_dir else None
        if self.cache_dir is not None and self.cache_dir.resolve().is_relative_to(self.root.resolve()):
            raise ValueError(f"data.cache_dir={str(cache_dir)!r} is inside data.root; the cache never writes into the dataset, choose another folder")
        self.drop_last = drop_last
        self.seed = seed
        self.synth = dict(synth) if synth else None
        self.train_set = self.val_set = self.test_set = None
        self._gt_depths: list[np.ndarray] | None = None
        self._gt_future: Future | None = None
        self.train_sampler: EpochSampler | None = None

    def prepare_data(self) -> None:
        """Generate the synthetic tree on first use (``synth``). Under a lock beside the root
        (``.<root>.lock``): runs started side by side on a fresh clone (``--parallel`` studies, a
        multirun's launcher) wait for the first one's tree instead of writing over it."""
        if self.synth is None:
            return
        from depthbins.files import exclusive_lock

        with exclusive_lock(Path(self.root).parent / f".{Path(self.root).name}.lock"):
            if split_path(self.split_dir, "train").is_file() and (Path(self.split_dir) / "gt_depths.npz").is_file():
                return
            from depthbins.data.synthetic.generator import SynthConfig, generate_dataset

            cfg = SynthConfig(root=str(self.root), **self.synth)
            print(f"[depthbins] generating the synthetic KITTI-format data at {self.root} (first use)")
            generate_dataset(cfg)

    def _path_of(self):
        if self.layout == "odometry":
            from depthbins.data.kitti.odometry import odom_path_of

            return odom_path_of(self.root, self.img_ext)
        return None

    def _dataset(self, stage: str, is_train: bool, limit: int | None) -> KittiRawDataset:
        path = split_path(self.split_dir, stage)
        entries = read_split_file(path)[:limit] if limit else read_split_file(path)
        check_entries_exist(self.root, entries, self.frame_offsets, self.img_ext, str(path), self.stereo, self._path_of())
        has_velo = (self.root / entries[0].folder / "velodyne_points").is_dir()
        if not is_train and self.val_depth_gt and has_velo and self.layout != "odometry":
            self._check_velodyne(entries, str(path))
        dataset_class = KittiRawDataset
        if self.layout == "odometry":
            from depthbins.data.kitti.odometry import KittiOdomDataset as dataset_class
        return dataset_class(
            self.root, entries, self.height, self.width, self.frame_offsets, self.num_scales, self.source_scales,
            is_train=is_train, img_ext=self.img_ext, resampler=self.resampler, intrinsics=self.intrinsics,
            depth_gt_shape=self.depth_gt_shape if (not is_train and self.val_depth_gt and has_velo) else None,
            seed=self.seed, cache_dir=self.cache_dir, stereo=self.stereo, trajectories=self.trajectories(entries, str(path)),
        )

    def trajectory(self, folder: str):
        """The recorded motion of one drive (or sequence) of the split lines' first column."""
        if self.layout == "odometry":
            from depthbins.data.motion import odometry_trajectory

            return odometry_trajectory(self.root, folder)
        from depthbins.data.kitti.oxts import oxts_trajectory

        return oxts_trajectory(self.root, folder)

    def trajectories(self, entries, source: str) -> dict | None:
        """``{folder: Trajectory}`` for the lines ``entries`` of ``source`` with ``motion``, each
        checked to cover its lines' triplets (:func:`~depthbins.data.motion.check_triplets`); ``None``
        without ``motion``. A missing or bad motion file raises the error that names it, now."""
        if not self.motion:
            return None
        from depthbins.data.motion import check_triplets

        out = {}
        for folder in sorted({e.folder for e in entries}):
            out[folder] = self.trajectory(folder)
            check_triplets(out[folder], [e.frame for e in entries if e.folder == folder], self.frame_offsets, f"the lines of {source} in {folder}")
        return out

    def _check_velodyne(self, entries, source: str) -> None:
        """Every validation frame's scan is read at every validation: a truncated one is refused
        now, not hours in, at the first validation (which would end the run between checkpoints)."""
        from depthbins.data.kitti.layout import velodyne_path
        from depthbins.data.kitti.velodyne import velodyne_problem

        bad = [p for p in (velodyne_problem(velodyne_path(self.root, e.folder, e.frame)) for e in entries) if p]
        if bad:
            more = f"\n  … and {len(bad) - 20} more" if len(bad) > 20 else ""
            raise DataError(f"{len(bad)} Velodyne scan(s) of the validation frames in {source} cannot be read:\n  "
                            + "\n  ".join(bad[:20]) + more + "\nRun depthbins-check-data for a full report, or data.val_depth_gt=false.")

    def setup(self, stage: str | None = None) -> None:
        if not self.root.is_dir():
            raise DataError(f"data.root={str(self.root)!r} does not exist")
        if not self.split_dir.is_dir():
            raise DataError(f"data.split_dir={str(self.split_dir)!r} does not exist")
        if stage in (None, "fit", "validate"):
            if self.train_set is None and stage in (None, "fit"):
                self.train_set = self._dataset("train", True, self.limit_train)
            if self.val_set is None:
                self.val_set = self._dataset("val", False, self.limit_val)
        if stage in (None, "test", "predict") and self.test_set is None:
            path = split_path(self.split_dir, "test")
            entries = read_split_file(path)
            check_entries_exist(self.root, entries, [0], self.img_ext, str(path), path_of=self._path_of())
            gt_path = self.split_dir / "gt_depths.npz"
            if not gt_path.is_file():
                load_gt_depths(gt_path)  # raises the DataError that says how to make it
            # Decompressing the Eigen maps takes seconds (zlib releases the GIL): it overlaps with
            # the model set-up, the loader workers' start and the first batches.
            pool = ThreadPoolExecutor(1, thread_name_prefix="gt_depths")
            self._gt_future = pool.submit(self._load_gt, gt_path, len(entries), path)
            pool.shutdown(wait=False)  # the thread ends with the load
            test_class = KittiTestDataset
            if self.layout == "odometry":
                from depthbins.data.kitti.odometry import KittiOdomTestDataset as test_class
            self.test_set = test_class(self.root, entries, self.height, self.width, self.img_ext, self.resampler, self.cache_dir)

    @staticmethod
    def _load_gt(gt_path: Path, lines: int, split_file: Path) -> list[np.ndarray]:
        maps = load_gt_depths(gt_path)
        if len(maps) != lines:
            raise DataError(f"{gt_path}: {len(maps)} maps for {lines} lines of {split_file}")
        return maps

    @property
    def gt_depths(self) -> list[np.ndarray] | None:
        """The test list's ground-truth maps, one ``(H, W)`` float32 array per line (loaded in the
        background by :meth:`setup`; the first access waits for them and raises their errors)."""
        if self._gt_future is not None:
            future, self._gt_future = self._gt_future, None
            self._gt_depths = future.result()
        return self._gt_depths

    def _loader(self, dataset, batch_size: int, drop_last: bool, sampler=None) -> DataLoader:
        return DataLoader(
            dataset, batch_size=batch_size, sampler=sampler, shuffle=False, num_workers=self.num_workers,
            pin_memory=self.pin_memory, persistent_workers=self.persistent_workers, drop_last=drop_last,
        )

    # ------------------------------------------------------------ resumption
    def state_dict(self) -> dict:
        """Saved in every checkpoint: the epoch and how many of its samples this rank consumed."""
        trainer = self.trainer
        if trainer is None or self.train_sampler is None:
            return {}
        processed = trainer.fit_loop.epoch_loop.batch_progress.current.processed
        # the epoch the sampler serves (after the last epoch completed, trainer.current_epoch is
        # already the next one, whose samples are not consumed)
        return {"epoch": int(self.train_sampler.epoch), "consumed_samples": int(processed) * int(self.batch_size)}

    def _trainer_epoch(self) -> int | None:
        return int(self.trainer.current_epoch) if self.trainer is not None else None

    def load_state_dict(self, state: dict) -> None:
        self._resume = (state["epoch"], state["consumed_samples"]) if state else None

    def train_dataloader(self) -> DataLoader:
        self.train_sampler = EpochSampler(len(self.train_set), self.seed, shuffle=True, epoch_fn=self._trainer_epoch)
        if getattr(self, "_resume", None):
            self.train_sampler.resume_at(*self._resume)
            self._resume = None
        return self._loader(self.train_set, self.batch_size, self.drop_last, self.train_sampler)

    def val_dataloader(self) -> DataLoader:
        return self._loader(self.val_set, self.eval_batch_size, False)

    def test_dataloader(self) -> DataLoader:
        return self._loader(self.test_set, self.eval_batch_size, False)
