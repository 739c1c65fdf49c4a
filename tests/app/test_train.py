"""The real training entry point, end to end, on the tiny synthetic tree."""

from __future__ import annotations

import json

import pytest
import torch

from tests.app.helpers import data_args, status, train

pytestmark = pytest.mark.slow


@pytest.mark.parametrize("strategy", ["continuous", "ud", "sid", "addv"])
def test_smoke_run_of_each_strategy(strategy, kitti_tree, tmp_path):
    run_dir = tmp_path / "run"
    out = train(*data_args(kitti_tree), "debug=fast", f"discretization={strategy}", "bins=8", f"hydra.run.dir={run_dir}")
    assert out.returncode == 0, out.stderr[-3000:]
    assert status(run_dir)["status"] == "completed"
    metrics = json.loads((run_dir / "metrics.json").read_text())["metrics"]
    assert {"test/abs_rel", "test/a1", "test/const_abs_rel", "train/loss"} <= set(metrics)
    assert "Eigen evaluation" in out.stdout and "AbsRel" in out.stdout
    assert (run_dir / "checkpoints" / "last.ckpt").is_file()
    ckpt = torch.load(run_dir / "checkpoints" / "last.ckpt", map_location="cpu", weights_only=False)
    assert ckpt["depthbins_config"]["bins"] == 8 and "KittiDataModule" in ckpt
    assert (run_dir / ".hydra" / "config.yaml").is_file()
    assert list((run_dir / "csv").glob("metrics.csv"))


def test_a_second_run_never_overwrites_a_run_directory(kitti_tree, tmp_path):
    run_dir = tmp_path / "run"
    first = train(*data_args(kitti_tree), "debug=fast", "test=false", f"hydra.run.dir={run_dir}")
    assert first.returncode == 0, first.stderr[-2000:]
    before = {p.name: p.stat().st_mtime_ns for p in (run_dir / "checkpoints").iterdir()}
    second = train(*data_args(kitti_tree), "debug=fast", "test=false", f"hydra.run.dir={run_dir}")
    assert second.returncode != 0 and "already holds checkpoints" in second.stderr
    assert before == {p.name: p.stat().st_mtime_ns for p in (run_dir / "checkpoints").iterdir()}


def test_wandb_offline_writes_a_run_and_keeps_its_id(kitti_tree, tmp_path):
    run_dir = tmp_path / "run"
    out = train(*data_args(kitti_tree), "debug=fast", "logger=wandb", "test=false", f"hydra.run.dir={run_dir}", "callbacks.visualize.every_n_steps=1")
    assert out.returncode == 0, out.stderr[-2000:]
    run_id = (run_dir / "wandb_run_id.txt").read_text().strip()
    assert list((run_dir / "wandb").glob(f"offline-run-*-{run_id}"))


def test_default_run_directory_under_the_log_dir(kitti_tree, tmp_path):
    out = train(*data_args(kitti_tree), "debug=fast", "test=false", f"paths.log_dir={tmp_path / 'logs'}")
    assert out.returncode == 0, out.stderr[-2000:]
    (run_dir,) = (tmp_path / "logs" / "train" / "runs").iterdir()
    assert status(run_dir)["status"] == "completed" and (run_dir / ".hydra" / "config.yaml").is_file()
