"""The KITTI odometry layout end to end: generated sequences, the loader, the data checker, and
depthbins-eval-pose on a trained checkpoint."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from tests.app import warm
from tests.app.helpers import BIN, env, train

ODOM = dict(drives=1, frames=8, image_scale=0.2, ext="png", workers=1, val_fraction=0.2)


@pytest.fixture(scope="module")
def odom_tree(module_dir):
    from depthbins.data.synthetic.generator import SynthConfig, generate_odometry

    root = module_dir / "kitti_odom"
    split_dir = generate_odometry(SynthConfig(root=str(root), **ODOM), sequences=(9,), train_sequences=(3,))
    return root, split_dir


def test_the_odometry_loader_reads_its_layout(odom_tree):
    from depthbins.data.datamodule import KittiDataModule
    from depthbins.data.kitti.odometry import KittiOdomDataset, odom_image_path, read_poses
    from depthbins.data.kitti.splits import SplitEntry, read_split_file

    root, split_dir = odom_tree
    assert odom_image_path(root, "9", 0, "l").is_file() and odom_image_path(root, "3", 7, "r").is_file()
    assert read_poses(root / "poses" / "09.txt").shape == (8, 4, 4)
    entries = read_split_file(split_dir / "train_files.txt")
    assert {e.folder for e in entries} == {"3"} and {e.side for e in entries} == {"l", "r"}
    dm = KittiDataModule(str(root), str(split_dir), 64, 192, layout="odometry", img_ext="png", val_depth_gt=False, num_workers=0, resampler="fast")
    dm.setup("fit")
    assert tuple(dm.train_set[0]["sources"][0].shape) == (2, 3, 64, 192) and "depth_gt" not in dm.train_set[0]
    e = dm.train_set.entries[0]
    item = KittiOdomDataset(root, [e], 64, 192, resampler="fast")[0]  # not flipped
    previous = KittiOdomDataset(root, [SplitEntry(e.folder, e.frame - 1, e.side)], 64, 192, frame_offsets=(0,), resampler="fast")[0]
    torch.testing.assert_close(item["sources"][0][0], previous["target"][0])
    per_drive = KittiOdomDataset(root, entries, 64, 192, intrinsics="per_drive", resampler="fast")[0]["K"][0]
    assert per_drive[0, 0] > 0 and abs(per_drive[0, 2].item() - 96) < 10  # P2 normalised by the image size


def test_the_checker_reads_odometry(odom_tree, tmp_path):
    import shutil

    from depthbins.data.check import check_dataset
    from depthbins.data.kitti.odometry import load_odom_calibration, odom_image_path

    root, split_dir = odom_tree
    assert check_dataset(root, split_dir, img_ext="png", layout="odometry", workers=1) == []
    copy = tmp_path / "odom"
    shutil.copytree(root, copy)
    odom_image_path(copy, "9", 3, "l").unlink()
    (copy / "sequences" / "03" / "calib.txt").write_text("P0: 1 0 0 0 0 1 0 0 0 0 1 0\n")
    load_odom_calibration.cache_clear()
    problems = [str(p) for p in check_dataset(copy, copy / "splits", img_ext="png", layout="odometry", workers=1, decode=False)]
    assert any("test_files_09.txt:3" in p and "neighbour +1" in p for p in problems)  # the pair (2, 3) of the pose test list
    assert any("calib.txt: calibration key 'P2' is missing" in p for p in problems)
    load_odom_calibration.cache_clear()


@pytest.mark.slow
def test_eval_pose_scores_a_trained_checkpoint(odom_tree, tmp_path):
    root, split_dir = odom_tree
    run_dir = tmp_path / "run"
    out = train("data=kitti_odom", f"data.root={root}", f"data.split_dir={split_dir}", "debug=fast", "test=false", f"hydra.run.dir={run_dir}")
    assert out.returncode == 0, out.stderr[-3000:]
    ckpt = run_dir / "checkpoints" / "last.ckpt"
    res = warm.run([str(BIN / "depthbins-eval-pose"), f"ckpt_path={ckpt}", f"data.root={root}", f"data.split_dir={split_dir}", "sequence=9", "num_workers=0"],
                   env=env(), timeout=600)
    assert res.returncode == 0, res.stderr[-3000:]
    assert "Trajectory error:" in res.stdout
    metrics = json.loads((run_dir / "checkpoints" / "last.pose_09" / "metrics.json").read_text())["metrics"]
    assert np.isfinite(metrics["pose/ate_mean"]) and metrics["pose/snippets"] == 7
    assert np.load(run_dir / "checkpoints" / "last.pose_09" / "poses.npy").shape == (7, 4, 4)
    bad = warm.run([str(BIN / "depthbins-eval-pose"), f"ckpt_path={ckpt}", f"data.root={root}", f"data.split_dir={split_dir}", "sequence=10"],
                   env=env(), timeout=600)
    assert bad.returncode == 1 and "test_files_10.txt: split file is missing" in bad.stderr


def test_the_odometry_poses_give_each_cameras_distances_for_velocity_supervision(odom_tree, tmp_path):
    import shutil

    from depthbins.data.check import check_dataset
    from depthbins.data.datamodule import KittiDataModule
    from depthbins.data.synthetic.generator import SynthConfig, SyntheticDrive

    root, split_dir = odom_tree
    drive = SyntheticDrive(SynthConfig(root=str(root), **ODOM), 1003)  # sequence 3's scene and trajectory
    dm = KittiDataModule(str(root), str(split_dir), 64, 192, layout="odometry", img_ext="png", val_depth_gt=False, num_workers=0, resampler="fast",
                         motion=True)
    dm.setup("fit")
    for i in (0, 3):
        e, sample = dm.train_set.entries[i], dm.train_set[i]
        camera = 2 if e.side == "l" else 3
        expected = [np.linalg.norm(drive.camera_centre(e.frame + o, camera) - drive.camera_centre(e.frame, camera)) for o in (-1, 1)]
        np.testing.assert_allclose(sample["distance"].numpy(), expected, rtol=1e-5)  # poses/<nn>.txt holds 7 digits
    copy = tmp_path / "odom"
    shutil.copytree(root, copy)
    (copy / "poses" / "03.txt").unlink()
    problems = [str(p) for p in check_dataset(copy, copy / "splits", img_ext="png", layout="odometry", workers=1, decode=False, motion=True)]
    assert any("03.txt: ground-truth poses are missing for sequence 03" in p for p in problems), problems
    with pytest.raises(Exception, match="ground-truth poses are missing for sequence 03"):
        KittiDataModule(str(copy), str(copy / "splits"), 64, 192, layout="odometry", img_ext="png", val_depth_gt=False, num_workers=0, motion=True).setup("fit")
