"""A 2-process DDP smoke run on the CPU (gloo)."""

from __future__ import annotations

import json

import pytest

from tests.app.helpers import data_args, status, train

pytestmark = pytest.mark.slow


def test_ddp_two_processes_on_cpu(kitti_tree, tmp_path):
    run_dir = tmp_path / "run"
    out = train(*data_args(kitti_tree), "debug=fast", "trainer=ddp", "trainer.accelerator=cpu", "trainer.max_steps=2", "+trainer.limit_train_batches=2", f"hydra.run.dir={run_dir}", timeout=900)
    assert out.returncode == 0, out.stderr[-3000:]
    assert status(run_dir)["status"] == "completed"
    assert "test/abs_rel" in json.loads((run_dir / "metrics.json").read_text())["metrics"]
    assert "GLOBAL_RANK: 1" in out.stderr or "world_size=2" in (out.stdout + out.stderr).replace(" ", "") or "MEMBER: 2/2" in out.stderr
