"""The studies (``studies/``) run from their documented commands: the uniformizing study trains two
steps and its plot draws the record; the ones that need a checkout from outside (Monodepth2,
mono-uncertainty) parse their options here and run where the checkout is."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import cv2
import pytest

ROOT = Path(__file__).resolve().parents[1]


def _study(*args: str, timeout: int = 600) -> subprocess.CompletedProcess:
    env = {**os.environ, "OMP_NUM_THREADS": "1", "WANDB_MODE": "offline"}
    return subprocess.run([sys.executable, "-m", *args], capture_output=True, text=True, cwd=ROOT, env=env, timeout=timeout)


def test_the_uniformizing_study_trains_and_its_plot_draws_the_record(kitti_tree, tmp_path):
    root, _ = kitti_tree
    record = tmp_path / "abs.json"
    out = _study("studies.uniformizing_study", "--data-root", str(root), "--strategy", "addv", "--bins", "8", "--steps", "2", "--every", "1",
                 "--test-images", "2", "--batch", "2", "--out", str(record))
    assert out.returncode == 0, out.stderr[-3000:]
    data = json.loads(record.read_text())
    assert data and isinstance(data, dict)
    png = tmp_path / "curves.png"
    out = _study("studies.plot_uniformizing", str(record), "--out", str(png))
    assert out.returncode == 0, out.stderr[-3000:]
    image = cv2.imread(str(png))
    assert image is not None and image.shape[0] > 100 and image.std() > 0


@pytest.mark.parametrize("study", ["monodepth2_train", "monodepth2_step_check", "mono_uncertainty_check", "mini_tables", "uncertainty_trained"])
def test_every_study_module_starts_from_its_documented_command(study):
    out = _study(f"studies.{study}", "--help", timeout=120)
    assert out.returncode == 0 and "usage:" in out.stdout, out.stderr[-2000:]


@pytest.mark.skipif(not os.environ.get("MONODEPTH2_DIR"), reason="needs a Monodepth2 checkout ($MONODEPTH2_DIR)")
def test_the_monodepth2_study_trains_with_the_real_trainer(kitti_tree, tmp_path):
    root, _ = kitti_tree
    out = _study("studies.monodepth2_train", "--data-root", str(root), "--steps", "2", "--every", "1", "--test-images", "2", "--batch", "2",
                 "--out", str(tmp_path / "md2.json"))
    assert out.returncode == 0, out.stderr[-3000:]
    assert json.loads((tmp_path / "md2.json").read_text())


def test_the_metric_depth_study_trains_evaluates_and_records_both_rows(kitti_tree, tmp_path):
    root, split_dir = kitti_tree
    record = tmp_path / "metric.json"
    out = _study("studies.metric_depth", "--seeds", "0", "--variants", "mv", "--out-dir", str(tmp_path / "runs"), "--out", str(record),
                 "data=kitti", f"data.root={root}", f"data.split_dir={split_dir}", "debug=fast", "trainer.max_steps=2", "callbacks.epoch_checkpoint=null")
    assert out.returncode == 0, out.stderr[-3000:]
    data = json.loads(record.read_text())
    (row,) = data["rows"]
    assert row["variant"] == "mv" and row["abs_rel_unscaled"] > 0 and row["abs_rel_median_scaled"] > 0 and row["ratio_mean"] > 0
    assert "median ratio" in data["table"] and "mv seed 0: ratio" in out.stdout and data["command"].startswith("python -m studies.metric_depth")


def test_the_trained_uncertainty_figure_reads_a_folder_of_single_runs_by_row_and_seed(tmp_path):
    from depthbins.metrics.calibration import LEVELS, level_name

    for row, seed, share in (("addv32", 0, 0.9), ("addv32", 1, 0.7), ("continuous_log", 0, 0.2), ("elsewhere", 0, 0.5)):
        folder = tmp_path / (f"{row}_seed{seed}" if row != "elsewhere" else "notes")
        folder.mkdir()
        metrics = {f"test/cover{level_name(p)}/depth_std": share * p for p in LEVELS}
        (folder / "metrics.json").write_text(json.dumps({"metrics": metrics}))
    from studies.uncertainty_trained import coverage_curves, figure, run_folders

    curves = coverage_curves(tmp_path, runs=True)
    assert list(curves) == ["continuous_log: depth_std", "addv32: depth_std"]  # the lanes' order; the folder of no row is not read
    assert [len(c) for c in curves.values()] == [1, 2] and curves["addv32: depth_std"][1][4] == pytest.approx(0.7 * 0.5)
    assert run_folders(tmp_path, "addv32", ["0", "2"], runs=True) == [tmp_path / "addv32_seed0", tmp_path / "addv32_seed2"]
    assert run_folders(tmp_path, "addv32", ["0", "2"]) == [tmp_path / "addv32" / "0", tmp_path / "addv32" / "1"]
    png = figure(tmp_path, tmp_path / "reliability.png", runs=True)
    image = cv2.imread(str(png))
    assert image is not None and image.shape[0] > 100 and image.std() > 0
