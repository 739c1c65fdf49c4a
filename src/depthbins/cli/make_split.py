"""``depthbins-make-split``: build train/val/test split files from any KITTI-layout root.
::

    depthbins-make-split data=kitti data.root=/data/raw data.split_dir=/data/splits/mine \
        'test_drives=[2011_09_26_drive_0002_sync]' val_fraction=0.1

Frames whose neighbours (data.frame_offsets) exist become train/val lines; every test_stride-th
left frame of the held-out drives becomes a test line. Existing split files are kept unless force=true.
"""

from __future__ import annotations

import sys
from pathlib import Path

from omegaconf import DictConfig

from depthbins.cli._hydra import hydra_app


@hydra_app("data_tool")
def main(cfg: DictConfig) -> None:
    from depthbins.data.errors import DataError
    from depthbins.data.kitti.make_split import build_split, write_split_dir
    from depthbins.data.kitti.splits import SPLIT_FILES

    split_dir = Path(cfg.data.split_dir)
    existing = [split_dir / f for f in SPLIT_FILES.values() if (split_dir / f).exists()]
    if existing and not cfg.force:
        sys.exit(f"depthbins-make-split: {', '.join(map(str, existing))} exist; pass force=true to replace them")
    try:
        split = build_split(cfg.data.root, cfg.data.img_ext, list(cfg.data.frame_offsets), list(cfg.test_drives), cfg.val_fraction, cfg.test_stride, seed=cfg.seed)
    except DataError as err:
        sys.exit(f"depthbins-make-split: {err}")
    write_split_dir(split_dir, split)
    print(f"wrote {split_dir}: " + ", ".join(f"{k} {len(v)}" for k, v in split.items()))


if __name__ == "__main__":
    main()
