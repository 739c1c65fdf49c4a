"""``depthbins-eval-pose``: a checkpoint's pose network on a KITTI odometry sequence, scored like
Monodepth2's ``evaluate_pose.py`` (:mod:`depthbins.metrics.pose`: 5-frame snippets, ATE with
per-snippet scale alignment, mean ± std).

The pairs are consecutive frames ``(i, i + 1)`` of ``test_files_<nn>.txt`` (Monodepth2's odometry
test lists, in ``data.split_dir``), at the checkpoint's training resolution, through
``PoseNet.relative_pose(frame i, frame i + 1, +1)`` — Monodepth2's ``cam_T_cam`` for frame +1.
The ground truth is ``<root>/poses/<nn>.txt``.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import torch
from omegaconf import DictConfig, OmegaConf

from depthbins.app.results import output_dir, write_metrics
from depthbins.config import ConfigError
from depthbins.errors import DataError


def evaluate_pose(cfg: DictConfig) -> dict[str, float]:
    from torch.utils.data import DataLoader

    from depthbins.app.logs import single_log
    from depthbins.data.kitti.odometry import KittiOdomDataset, odom_path_of, poses_path, read_poses
    from depthbins.data.kitti.raw_dataset import check_entries_exist
    from depthbins.data.kitti.splits import odom_test_file, read_split_file
    from depthbins.stack import load_module, resolve_device
    from depthbins.metrics.pose import snippet_ates

    single_log()
    for key in ("root", "split_dir"):
        if OmegaConf.is_missing(cfg.data, key) or not cfg.data.get(key):
            raise ConfigError(f"data.{key} is required: " + ("the KITTI odometry folder (sequences/<nn>/image_2, poses/<nn>.txt)" if key == "root"
                                                             else "the folder of Monodepth2's test_files_<nn>.txt") + f", e.g. data.{key}=/data/kitti_odom")
    try:
        sequence = int(cfg.sequence)
    except (TypeError, ValueError):
        raise ConfigError(f"sequence={cfg.sequence!r} must be a KITTI odometry sequence number (Monodepth2 reports 9 and 10)") from None
    module, train_cfg = load_module(cfg.ckpt_path)
    if train_cfg.get("data", {}).get("frame_offsets") == [0]:
        raise ConfigError(f"{cfg.ckpt_path} was trained stereo-only (data.frame_offsets=[0]): its pose network never learned")
    root, split_dir = Path(cfg.data.root), Path(cfg.data.split_dir)
    split_file = split_dir / odom_test_file(sequence)
    entries = read_split_file(split_file)
    check_entries_exist(root, entries, [0, 1], cfg.data.img_ext, str(split_file), path_of=odom_path_of(root, cfg.data.img_ext))
    gt = read_poses(poses_path(root, sequence))
    if len(gt) < len(entries) + 1:
        raise DataError(f"{poses_path(root, sequence)}: {len(gt)} poses for the {len(entries)} pairs of {split_file}")
    height, width = int(train_cfg.data.height), int(train_cfg.data.width)
    dataset = KittiOdomDataset(root, entries, height, width, frame_offsets=(0, 1), num_scales=1, img_ext=cfg.data.img_ext, resampler=cfg.data.resampler)
    loader = DataLoader(dataset, batch_size=int(cfg.batch_size), shuffle=False, num_workers=int(cfg.num_workers))
    device = resolve_device(cfg.device)
    pose_net = module.model.pose_net.to(device).eval()
    t0 = time.perf_counter()
    predictions = []
    with torch.no_grad():
        for batch in loader:
            first = batch["target"][0].to(device).float() / 255
            second = batch["sources"][0][:, 0].to(device).float() / 255
            predictions.append(pose_net.relative_pose(first, second, 1).cpu().double().numpy())
    pred = np.concatenate(predictions)
    ates = snippet_ates(pred, gt[: len(pred) + 1])
    seconds = time.perf_counter() - t0
    result = {"pose/ate_mean": float(np.mean(ates)), "pose/ate_std": float(np.std(ates)), "pose/snippets": float(len(ates))}
    print(f"\n{cfg.ckpt_path} on odometry sequence {sequence:02d} ({len(pred)} pairs, {seconds:.1f} s):\n"
          f"   Trajectory error: {result['pose/ate_mean']:0.3f}, std: {result['pose/ate_std']:0.3f}  (5-frame snippets, Monodepth2's ATE)")
    ckpt = Path(cfg.ckpt_path)
    out = output_dir(ckpt, f"pose_{sequence:02d}")
    write_metrics(out, result, {"ckpt_path": str(ckpt), "sequence": sequence, "split_file": str(split_file), "seconds": seconds})
    np.save(out / "poses.npy", pred.astype(np.float32))
    print(f"wrote {out / 'metrics.json'}, metrics.csv and poses.npy")
    return result
