"""Metric depth from monocular video: ``supervision=mv`` end to end on KITTI raw's layout (OXTS) and
on your own footage (``speed.csv`` from ``depthbins-prepare-video speed=…``, ``poses.txt``); a drive
without its motion refused before training; evaluation and prediction in metres."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import cv2
import numpy as np
import torch

from tests.app import warm
from tests.app.helpers import BIN, data_args, env, status, train

FAST = ["debug=fast", "trainer.max_steps=2", "callbacks.epoch_checkpoint=null"]


def test_supervision_mv_trains_a_metric_model_that_eval_scores_in_metres_beside_the_median_scaled_row(kitti_tree, tmp_path):
    run_dir = tmp_path / "run"
    out = train(*data_args(kitti_tree), "supervision=mv", *FAST, "test=false", f"hydra.run.dir={run_dir}")
    assert out.returncode == 0, out.stderr[-3000:]
    assert status(run_dir)["status"] == "completed"
    ckpt = run_dir / "checkpoints" / "last.ckpt"
    saved = torch.load(ckpt, map_location="cpu", weights_only=True)
    assert saved["hyper_parameters"]["metric"] is True and saved["depthbins_config"]["loss"]["velocity_weight"] == 0.5
    header = (run_dir / "csv" / "metrics.csv").read_text().splitlines()[0].split(",")
    assert {"train/velocity", "train/translation_ratio", "train/metres_per_unit"} <= set(header), header

    scored = warm.run([str(BIN / "depthbins-eval"), f"ckpt_path={ckpt}", "uncertainty=none"], env=env(), timeout=300)
    assert scored.returncode == 0, scored.stderr[-2000:]
    assert "scaling=none (metric model)" in scored.stdout and "Median-scaled (per-image median ratio applied)" in scored.stdout
    written = json.loads((ckpt.parent / "last.eval" / "metrics.json").read_text())
    assert written["scaling"] == "none" and written["metric"] is True
    metrics = written["metrics"]
    assert metrics["test/ratio_mean"] > 0 and "test/median_scaled/abs_rel" in metrics
    assert metrics["test/median_scaled/abs_rel"] != metrics["test/abs_rel"]

    median = warm.run([str(BIN / "depthbins-eval"), f"ckpt_path={ckpt}", "uncertainty=none", "scaling=median"], env=env(), timeout=300)
    assert median.returncode == 0, median.stderr[-2000:]
    again = json.loads(next(p for p in ckpt.parent.glob("last.eval*/metrics.json") if json.loads(p.read_text())["scaling"] == "median").read_text())
    assert again["metrics"]["test/abs_rel"] == metrics["test/median_scaled/abs_rel"]
    bad = warm.run([str(BIN / "depthbins-eval"), f"ckpt_path={ckpt}", "scaling=metres"], env=env(), timeout=300)
    assert bad.returncode != 0 and "scaling='metres': expected one of median, none, stereo" in bad.stderr

    root, _ = kitti_tree
    image = next(root.glob("*/*_sync/image_02/data/*.jpg"))
    predicted = warm.run([str(BIN / "depthbins-predict"), f"ckpt_path={ckpt}", f"input={image}", f"output_dir={tmp_path / 'pred'}"], env=env(), timeout=300)
    assert predicted.returncode == 0, predicted.stderr[-2000:]
    assert "depth in metres" in predicted.stdout
    assert json.loads((tmp_path / "pred" / "predictions.json").read_text())["depth_unit"] == "metres"
    other = tmp_path / "other.ckpt"
    shutil.copy(ckpt, other)
    second = next(p for p in root.glob("*/*_sync/image_02/data/*.jpg") if p.name != image.name)
    mixed = warm.run([str(BIN / "depthbins-predict"), f"ckpt_path={other}", f"input={second}", f"output_dir={tmp_path / 'pred'}"], env=env(), timeout=300)
    assert mixed.returncode != 0 and "predictions.json describes the outputs of" in mixed.stderr  # one folder, one checkpoint's unit


def test_supervision_mv_on_a_drive_without_oxts_is_refused_before_training_naming_the_drive(kitti_copy, tmp_path):
    from depthbins.data.check import check_dataset
    from depthbins.data.kitti.splits import read_split_file

    root, split_dir = kitti_copy
    folder = read_split_file(split_dir / "train_files.txt")[0].folder
    shutil.rmtree(root / folder / "oxts")
    run_dir = tmp_path / "run"
    out = train("data=kitti", f"data.root={root}", f"data.split_dir={split_dir}", "supervision=mv", *FAST, "test=false", f"hydra.run.dir={run_dir}")
    assert out.returncode == 1
    assert f"drive {folder} has no oxts/ (GPS/IMU) folder" in out.stderr and "Traceback" not in out.stderr
    assert not (run_dir / "checkpoints").exists() or not any((run_dir / "checkpoints").iterdir())
    problems = [str(p) for p in check_dataset(root, split_dir, decode=False, motion=True)]
    assert any(f"drive {folder} has no oxts/" in p for p in problems), problems
    assert not check_dataset(root, split_dir, decode=False, motion=False)


def _video(frames: list[Path], path: Path) -> None:
    images = [cv2.imread(str(f)) for f in frames]
    h, w = images[0].shape[:2]
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 10, (w, h))
    for image in images:
        writer.write(image)
    writer.release()


def test_own_footage_with_speed_csv_or_poses_txt_trains_a_metric_model(kitti_tree, tmp_path):
    from depthbins.data.synthetic.generator import SynthConfig, SyntheticDrive
    from tests.conftest import TINY

    root, _ = kitti_tree
    drives = sorted(root.glob("*/*_sync"))[:2]
    videos = tmp_path / "videos"
    videos.mkdir()
    for drive in drives:
        _video(sorted((drive / "image_02" / "data").glob("*.jpg")), videos / f"{drive.name}.avi")
    mine = tmp_path / "mine"
    prepared = warm.run([str(BIN / "depthbins-prepare-video"), f"input={videos}", f"output={mine}", "fps=10", "hfov=81.5", "static_threshold=0", "speed=9.5"],
                        env=env(), timeout=300)
    assert prepared.returncode == 0, prepared.stderr[-2000:]
    assert "supervision=mv" in prepared.stdout
    first, second = (mine / d.name for d in drives)
    speed = np.loadtxt(first / "speed.csv", delimiter=",", skiprows=1)
    np.testing.assert_allclose(speed[:, 0], np.arange(len(speed)) * 0.1, atol=1e-6)
    assert (speed[:, 1] == 9.5).all() and len(speed) == len(list(first.glob("*.jpg")))
    # the second sequence: the camera's own poses instead (poses.txt, KITTI odometry's layout)
    (second / "speed.csv").unlink()
    index = next(i for i in range(TINY["drives"]) if SyntheticDrive(SynthConfig(root=str(root), **TINY), i).name == drives[1].name)
    drive = SyntheticDrive(SynthConfig(root=str(root), **TINY), index)
    lines = []
    for frame in range(TINY["frames"]):
        T = np.eye(4)[:3]
        T[:, 3] = drive.camera_centre(frame, 2) - drive.camera_centre(0, 2)
        lines.append(" ".join(f"{v:.9e}" for v in T.ravel()))
    (second / "poses.txt").write_text("\n".join(lines) + "\n")

    run_dir = tmp_path / "run"
    out = train("data=folder", f"data.root={mine}", "supervision=mv", *FAST, "data.val_sequences=[" + second.name + "]", f"hydra.run.dir={run_dir}")
    assert out.returncode == 0, out.stderr[-3000:]
    saved = torch.load(run_dir / "checkpoints" / "last.ckpt", map_location="cpu", weights_only=True)
    assert saved["hyper_parameters"]["metric"] is True
    header = (run_dir / "csv" / "metrics.csv").read_text().splitlines()[0].split(",")
    assert {"train/velocity", "train/translation_ratio", "train/metres_per_unit"} <= set(header), header

    (second / "poses.txt").unlink()
    refused = train("data=folder", f"data.root={mine}", "supervision=mv", *FAST, f"hydra.run.dir={tmp_path / 'run2'}")
    assert refused.returncode == 1 and f"sequence {second.name!r} has neither poses.txt nor speed.csv" in refused.stderr
