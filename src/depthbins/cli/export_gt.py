"""``depthbins-export-gt``: write ``gt_depths.npz`` (plain arrays, no pickles) for ``test_files.txt`` into
``data.split_dir``, as Monodepth2's ``export_gt_depth.py`` (camera 2, Velodyne forward depth).
::

    depthbins-export-gt data=kitti data.root=/data/kitti_raw data.split_dir=/data/splits/eigen
    depthbins-export-gt … variant=corrected      # standard duplicate handling
    depthbins-export-gt … gt_source=improved improved_dir=/data/data_depth_annotated
    depthbins-export-gt … format=monodepth2      # the object-array file Monodepth2's evaluate_depth.py reads

An existing file is never replaced without force=true.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

from omegaconf import DictConfig

from depthbins.cli._hydra import hydra_app


@hydra_app("data_tool")
def main(cfg: DictConfig) -> None:
    from depthbins.data.errors import DataError
    from depthbins.data.kitti.ground_truth import GT_LAYOUTS, export_gt_depths, save_gt_depths
    from depthbins.data.kitti.splits import read_split_file, split_path
    from depthbins.data.kitti.velodyne import load_improved_depth_png

    split_dir = Path(cfg.data.split_dir)
    output = split_dir / "gt_depths.npz"
    if cfg.data.get("layout", "raw") == "odometry":
        sys.exit("depthbins-export-gt: the odometry layout has no depth ground truth to export; its pose ground truth is "
                 f"{Path(cfg.data.root) / 'poses'}/<nn>.txt, read directly by depthbins-eval-pose")
    layout = cfg.get("format", "depthbins")
    if layout not in GT_LAYOUTS:
        sys.exit(f"depthbins-export-gt: format={layout!r} must be one of {', '.join(GT_LAYOUTS)}")
    try:
        entries = read_split_file(split_path(split_dir, "test"))
        t0 = time.perf_counter()
        if cfg.get("gt_source", "velodyne") == "improved":
            if output.exists() and not cfg.force:
                raise FileExistsError(f"{output} exists; pass force=true to overwrite it")
            base = Path(cfg.improved_dir)
            maps = [load_improved_depth_png(base / e.folder.split("/")[1] / "proj_depth" / "groundtruth" / "image_02" / f"{e.frame:010d}.png") for e in entries]
            save_gt_depths(maps, output, force=True, layout=layout)
        else:
            export_gt_depths(cfg.data.root, entries, output, cfg.variant, cfg.force, layout=layout)
    except (DataError, FileExistsError, OSError) as err:
        sys.exit(f"depthbins-export-gt: {err}")
    print(f"wrote {output}: {len(entries)} depth maps ({time.perf_counter() - t0:.1f} s)"
          + ("; Monodepth2's object-array layout: other tools read it with allow_pickle=True (depthbins without)" if layout == "monodepth2" else ""))


if __name__ == "__main__":
    main()
