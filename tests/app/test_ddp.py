"""A 2-process DDP smoke run on the CPU (gloo)."""

from __future__ import annotations

import json

import pytest
import torch

from tests.app.helpers import data_args, status, train

pytestmark = pytest.mark.slow


def test_ddp_two_processes_on_cpu(kitti_tree, tmp_path):
    run_dir = tmp_path / "run"
    out = train(*data_args(kitti_tree), "debug=fast", "trainer=ddp", "trainer.accelerator=cpu", "trainer.max_steps=2", "+trainer.limit_train_batches=2", f"hydra.run.dir={run_dir}", timeout=900)
    assert out.returncode == 0, out.stderr[-3000:]
    assert status(run_dir)["status"] == "completed"
    assert "test/abs_rel" in json.loads((run_dir / "metrics.json").read_text())["metrics"]
    log = out.stdout + out.stderr  # the job's log lines go to stdout, Python warnings to stderr
    assert "GLOBAL_RANK: 1, MEMBER: 2/2" in log, log[-3000:]
    assert "sync_dist=True" not in log  # epoch metrics are torchmetrics, reduced across ranks already


def test_ddp_inside_a_multirun_runs_each_job_once(kitti_tree, tmp_path):
    """Lightning would re-launch the DDP child with the whole sweep's command line; each job's
    child must run that job only, in that job's directory."""
    sweep = tmp_path / "sweep"
    out = train(*data_args(kitti_tree), "debug=fast", "trainer=ddp", "trainer.accelerator=cpu", "trainer.max_steps=2", "+trainer.limit_train_batches=2", "bins=4,8", f"hydra.sweep.dir={sweep}", multirun=True, timeout=900)
    assert out.returncode == 0, out.stderr[-3000:]
    jobs = sorted(p for p in sweep.iterdir() if p.is_dir())
    assert [p.name for p in jobs] == ["0", "1"]
    log = out.stdout + out.stderr
    assert log.count("Launching 2 jobs locally") == 1, log[-3000:]  # no child started the sweep again
    assert log.count("#1 : ") == 1
    first, second = log.split("#1 : ")
    assert all("GLOBAL_RANK: 1, MEMBER: 2/2" in part for part in (first, second))  # both jobs had two ranks
    for job, bins in zip(jobs, (4, 8)):
        assert status(job)["status"] == "completed"
        assert f"bins={bins}" in (job / ".hydra" / "overrides.yaml").read_text()
        assert "test/abs_rel" in json.loads((job / "metrics.json").read_text())["metrics"]
        ckpt = torch.load(job / "checkpoints" / "last.ckpt", map_location="cpu", weights_only=True)
        assert ckpt["state_dict"]["model.depth_net.decoder.decoder.10.prob.logits.conv.weight"].shape[0] == bins
