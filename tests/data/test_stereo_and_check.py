"""Stereo samples (Monodepth2's "s"), and the data checker reading what a configured run reads."""

from __future__ import annotations

import pytest
import torch

from depthbins.data.check import check_dataset
from depthbins.data.datamodule import KittiDataModule
from depthbins.data.kitti.calibration import load_calibration
from depthbins.data.kitti.layout import OTHER_SIDE, image_path, velodyne_path
from depthbins.data.kitti.raw_dataset import KittiRawDataset
from depthbins.data.kitti.splits import read_split_file

H, W = 64, 192


def test_a_stereo_sample_carries_the_other_camera_and_the_fixed_transform(kitti_tree):
    root, split_dir = kitti_tree
    entries = read_split_file(split_dir / "train_files.txt")
    ds = KittiRawDataset(root, entries, H, W, is_train=True, resampler="fast", stereo=True)
    for index in range(len(entries)):
        item = ds[index]
        e = entries[index]
        assert tuple(item["sources"][0].shape) == (3, 3, H, W)  # -1, +1, then "s"
        other = KittiRawDataset(root, [type(e)(e.folder, e.frame, OTHER_SIDE[e.side])], H, W, frame_offsets=(0,), resampler="fast")
        expected = other[0]["target"][0]
        if bool(item["flip"]):
            expected = expected.flip(-1)
        torch.testing.assert_close(item["sources"][0][2], expected)
        tx = (-1 if e.side == "l" else 1) * (-1 if bool(item["flip"]) else 1) * 0.1
        assert item["stereo_T"][0, 3].item() == pytest.approx(tx) and torch.equal(item["stereo_T"][:3, :3], torch.eye(3))
    stereo_only = KittiRawDataset(root, entries, H, W, frame_offsets=(0,), resampler="fast", stereo=True)[0]
    assert tuple(stereo_only["sources"][0].shape) == (1, 3, H, W)


def test_a_missing_stereo_pair_is_named_before_training(kitti_copy):
    root, split_dir = kitti_copy
    e = read_split_file(split_dir / "train_files.txt")[0]
    missing = image_path(root, e.folder, e.frame, OTHER_SIDE[e.side])
    missing.unlink()
    load_calibration.cache_clear()
    problems = [str(p) for p in check_dataset(root, split_dir, workers=1, decode=False, stereo=True)]
    assert any(f"whose stereo pair {missing} is not there" in p for p in problems)
    assert not any("stereo pair" in p for p in (str(p) for p in check_dataset(root, split_dir, workers=1, decode=False, stereo=False)) if str(missing) in p)
    with pytest.raises(Exception, match="stereo pair"):
        KittiDataModule(str(root), str(split_dir), H, W, stereo=True).setup("fit")


def test_a_truncated_validation_scan_is_found_by_the_checker(kitti_copy):
    """With data.val_depth_gt (the default) every validation reads its frame's Velodyne scan: a
    truncated one used to pass the check and stop training an epoch later."""
    root, split_dir = kitti_copy
    e = read_split_file(split_dir / "val_files.txt")[0]
    scan = velodyne_path(root, e.folder, e.frame)
    data = scan.read_bytes()
    scan.write_bytes(data[: len(data) // 2 + 3])
    load_calibration.cache_clear()
    problems = [str(p) for p in check_dataset(root, split_dir, workers=1, decode=False, val_depth_gt=True)]
    assert any(str(scan) in p and "truncated Velodyne file" in p and "every validation" in p for p in problems)
    assert not any(str(scan) in p for p in (str(p) for p in check_dataset(root, split_dir, workers=1, decode=False, val_depth_gt=False)))
