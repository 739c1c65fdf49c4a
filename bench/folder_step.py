"""Benchmark: a training step on your own footage (``data=folder``) against the same frames in the
KITTI layout (``data=kitti``), both through the real datamodule, loader worker and training job
config, alternated in rounds (issue 35 §5: the folder path must cost at most 1.05x the KITTI one).

The folder is a view of the full-size synthetic KITTI tree (``data/bench_kitti``, made on first use):
each drive's left frames, linked, with its ``P_rect_02`` as ``cam.txt``. Prints figures; asserts nothing.

    python bench/folder_step.py [--rounds 4] [--steps 6] [--height 96 --width 320 --batch 8]
    python bench/folder_step.py --kitti-root /data/my_kitti_format_set   # your own frames, both ways
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from timing import load_average, ratio_interval, rotated, verdict  # bench/, beside this file

ROOT = Path(__file__).resolve().parents[1]
TARGET = 1.05


def kitti_tree(root: Path) -> Path:
    from depthbins.data.synthetic.generator import SynthConfig, generate_dataset

    if not (root / "splits" / "train_files.txt").is_file():
        print(f"generating full-size synthetic KITTI at {root} …")
        generate_dataset(SynthConfig(root=str(root), drives=3, frames=25, test_drives=1, image_scale=1.0, azimuth_step=0.35))
    return root / "splits"


def folder_view(root: Path, split_dir: Path, out: Path, img_ext: str = "jpg") -> Path:
    """``out/<drive>/<frame>.<img_ext>`` linked to the drive's left frames, ``cam.txt`` from its P_rect_02, and
    the KITTI split's left-camera lines as ``<drive> <frame> l``."""
    from depthbins.data.folder.intrinsics import write_cam_txt
    from depthbins.data.kitti.calibration import load_calibration

    out.mkdir(parents=True, exist_ok=True)
    for drive in sorted(root.glob("*/*_sync")):
        seq = out / drive.name
        seq.mkdir(exist_ok=True)
        for frame in sorted((drive / "image_02" / "data").glob(f"*.{img_ext}")):
            if not (seq / frame.name).exists():
                (seq / frame.name).symlink_to(frame.resolve())
        cam_to_cam, _ = load_calibration(str(drive.parent))
        write_cam_txt(seq / "cam.txt", np.asarray(cam_to_cam["P_rect_02"]).reshape(3, 4)[:, :3])
    splits = out / "splits"
    splits.mkdir(exist_ok=True)
    for stage in ("train", "val"):
        lines = [line.split() for line in (split_dir / f"{stage}_files.txt").read_text().splitlines() if line.strip()]
        (splits / f"{stage}_files.txt").write_text("".join(f"{f.split('/')[-1]} {n} l\n" for f, n, side in lines if side == "l"))
    return splits


class StepTimes:
    """Lightning callback: the wall time of every training step (batch fetch included)."""

    def __new__(cls):
        import lightning as L

        class _StepTimes(L.Callback):
            def __init__(self):
                self.times, self._last = [], None

            def on_train_batch_end(self, trainer, *args):
                now = time.perf_counter()
                if self._last is not None:
                    self.times.append(now - self._last)
                self._last = now

        return _StepTimes()


def fit_steps(overrides: list[str], steps: int) -> float:
    """The median step time of ``steps`` training steps (after one) of the training job's config."""
    import hydra
    import lightning as L

    from depthbins.stack import compose_config

    cfg = compose_config(["logger=none", "test=false", *overrides])
    datamodule = hydra.utils.instantiate(cfg.data)
    module = hydra.utils.instantiate(cfg.model)
    timer = StepTimes()
    trainer = L.Trainer(max_steps=steps + 1, max_epochs=1000, logger=False, enable_checkpointing=False, enable_progress_bar=False,
                        enable_model_summary=False, limit_val_batches=0, num_sanity_val_steps=0, callbacks=[timer])
    trainer.fit(module, datamodule=datamodule)
    return float(np.median(timer.times))


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--rounds", type=int, default=4)
    ap.add_argument("--steps", type=int, default=6)
    ap.add_argument("--height", type=int, default=96)
    ap.add_argument("--width", type=int, default=320)
    ap.add_argument("--batch", type=int, default=8)
    ap.add_argument("--head", default="addv", help="discretization group (addv, continuous, …)")
    ap.add_argument("--kitti-root", type=Path, default=None,
                    help="a KITTI-format root of your own (with splits/train_files.txt and val_files.txt) instead of the synthetic one")
    ap.add_argument("--folder", type=Path, default=None, help="where the folder view of it is made (default data/bench_folder)")
    ap.add_argument("--resampler", default="fast", help="data.resampler of both (exact: the training default)")
    ap.add_argument("--img-ext", default="jpg", help="the frames' ending in that set (data.img_ext)")
    args = ap.parse_args()
    root = args.kitti_root or ROOT / "data" / "bench_kitti"
    split_dir = root / "splits" if args.kitti_root else kitti_tree(root)
    folder = args.folder or ROOT / "data" / "bench_folder"
    folder_splits = folder_view(root, split_dir, folder, args.img_ext)
    common = [f"discretization={args.head}", f"data.height={args.height}", f"data.width={args.width}", f"data.batch_size={args.batch}",
              "data.num_workers=1", f"data.resampler={args.resampler}"]
    kinds = {"kitti": ["data=kitti", f"data.root={root}", f"data.split_dir={split_dir}", "data.intrinsics=per_drive", "data.val_depth_gt=false",
                      f"data.img_ext={args.img_ext}"],
             "folder": ["data=folder", f"data.root={folder}", f"data.split_dir={folder_splits}"]}
    print(f"\nA training step, data=folder against data=kitti on the same frames ({args.head}, {args.width}x{args.height}, "
          f"B = {args.batch}, 1 loader worker), {args.rounds} rounds x {args.steps} steps, load {load_average()}")
    times: dict[str, list[float]] = {k: [] for k in kinds}
    for r in range(args.rounds):
        for kind in rotated(list(kinds), r):
            times[kind].append(fit_steps(common + kinds[kind], args.steps))
        print(f"  round {r + 1}: kitti {times['kitti'][-1]:.3f} s, folder {times['folder'][-1]:.3f} s a step", flush=True)
    ratios = [f / k for f, k in zip(times["folder"], times["kitti"])]
    med, lo, hi = ratio_interval(ratios)
    print(f"folder / kitti step: {med:.3f} [{lo:.3f}, {hi:.3f}] (target <= {TARGET}: {verdict(lo, hi, TARGET)}); load {load_average()}")


if __name__ == "__main__":
    main()
