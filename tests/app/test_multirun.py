"""Hydra multirun: one sweep directory, a subdirectory per job, failures reported, others finish."""

from __future__ import annotations

import json

import pytest

from tests.app.helpers import data_args, train

pytestmark = pytest.mark.slow


def test_multirun_sweep_with_failing_jobs(kitti_tree, tmp_path):
    sweep = tmp_path / "sweep"
    out = train(*data_args(kitti_tree), "debug=fast", "discretization=ud,sid,addv", "bins=1,8", f"hydra.sweep.dir={sweep}", "logger=wandb", multirun=True, timeout=900)
    jobs = sorted(p for p in sweep.iterdir() if p.is_dir() and p.name.isdigit())
    assert len(jobs) == 6
    statuses = {}
    for job in jobs:
        overrides = (job / ".hydra" / "overrides.yaml").read_text()
        statuses[job.name] = json.loads((job / "status.json").read_text())
        assert (job / ".hydra" / "config.yaml").is_file()
        if "bins=1" in overrides:
            assert statuses[job.name]["status"] == "failed" and "bins=1" in statuses[job.name]["error"]
        else:
            assert statuses[job.name]["status"] == "completed", statuses[job.name]
            assert "test/abs_rel" in json.loads((job / "metrics.json").read_text())["metrics"]
            # each job has its own tracker run, closed before the next
            assert len(list((job / "wandb").glob("offline-run-*"))) == 1
    assert sum(s["status"] == "completed" for s in statuses.values()) == 3
    assert out.returncode != 0  # the sweep reports its failures
    assert (sweep / "multirun.yaml").is_file()


def test_a_second_sweep_into_a_sweep_directory_is_refused(tmp_path):
    sweep = tmp_path / "sweep"
    sweep.mkdir()
    (sweep / "multirun.yaml").write_text("hydra: {}\n")
    out = train("debug=fast", "bins=4,8", f"hydra.sweep.dir={sweep}", multirun=True, timeout=300)
    assert out.returncode == 1 and "already holds a sweep (multirun.yaml)" in out.stderr
    assert sorted(p.name for p in sweep.iterdir()) == [".depthbins.lock", "multirun.yaml"]
