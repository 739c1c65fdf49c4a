"""``depthbins-check-data``: report every problem of a dataset before training (exit 1 if any).

    depthbins-check-data data=kitti data.root=/data/kitti_raw data.split_dir=/data/splits/eigen_zhou
"""

from __future__ import annotations

import sys
import time

from omegaconf import DictConfig

from depthbins.cli._hydra import hydra_app


@hydra_app("data_tool")
def main(cfg: DictConfig) -> None:
    from depthbins.data.check import check_dataset

    t0 = time.perf_counter()
    problems = check_dataset(cfg.data.root, cfg.data.split_dir, list(cfg.data.frame_offsets), cfg.data.img_ext, workers=cfg.workers, decode=cfg.decode,
                             val_depth_gt=bool(cfg.data.get("val_depth_gt", True)), stereo=bool(cfg.data.get("stereo", False)),
                             layout=str(cfg.data.get("layout", "raw")), motion=bool(cfg.data.get("motion", False)))
    took = time.perf_counter() - t0
    if problems:
        for p in problems:
            print(p)
        print(f"\n{len(problems)} problem(s) in {cfg.data.root} / {cfg.data.split_dir} ({took:.1f} s)", file=sys.stderr)
        sys.exit(1)
    print(f"ok: {cfg.data.root} with the splits in {cfg.data.split_dir} ({took:.1f} s)")


if __name__ == "__main__":
    main()
