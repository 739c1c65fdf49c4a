"""Exact resume: a run killed with SIGKILL mid-epoch, resumed from its last step checkpoint, ends
with the same weights as the uninterrupted run (CPU, deterministic, tiny config)."""

from __future__ import annotations

import signal

import pytest
import torch

from tests.app.helpers import data_args, status, train

pytestmark = pytest.mark.slow

# 10 training lines / batch 2 = 5 steps per epoch; 8 steps = an epoch and a half; a checkpoint every 2
COMMON = [
    "debug=fast", "test=false", "data.limit_train=10", "trainer.max_steps=8", "trainer.max_epochs=5",
    "++trainer.limit_val_batches=0", "trainer.deterministic=true", "callbacks.step_checkpoint.every_n_train_steps=2",
    "model.scheduler.milestones=[1]",
]


def _weights(run_dir):
    return torch.load(run_dir / "checkpoints" / "last.ckpt", map_location="cpu", weights_only=False)


def test_sigkill_then_resume_equals_uninterrupted(kitti_tree, tmp_path):
    full, broken = tmp_path / "full", tmp_path / "broken"
    a = train(*data_args(kitti_tree), *COMMON, f"hydra.run.dir={full}")
    assert a.returncode == 0, a.stderr[-3000:]
    # killed after step 3 (mid-epoch 0); the last complete checkpoint is step 2
    b = train(*data_args(kitti_tree), *COMMON, f"hydra.run.dir={broken}", "+callbacks.kill._target_=depthbins.lightning.callbacks.KillAtStep", "+callbacks.kill.step=3")
    assert b.returncode == -signal.SIGKILL
    assert _weights(broken)["global_step"] == 2
    assert status(broken)["status"] == "running"  # it never got to record an end
    c = train(f"resume={broken}")
    assert c.returncode == 0, c.stderr[-3000:]
    assert status(broken)["status"] == "completed"
    ref, res = _weights(full), _weights(broken)
    assert res["global_step"] == ref["global_step"] == 8 and res["epoch"] == ref["epoch"]
    for key, value in ref["state_dict"].items():
        assert torch.equal(value, res["state_dict"][key]), key
    for s_ref, s_res in zip(ref["optimizer_states"][0]["state"].values(), res["optimizer_states"][0]["state"].values()):
        assert torch.equal(s_ref["exp_avg"], s_res["exp_avg"])
    assert ref["lr_schedulers"][0]["last_epoch"] == res["lr_schedulers"][0]["last_epoch"]
    # the same run directory and the same tracker id, the original config kept
    assert (broken / ".hydra" / "config.yaml").is_file() and list((broken / ".hydra").glob("resumed_*"))
    # the first attempt's CSV log is kept; the resumed one writes beside it
    assert (broken / "csv" / "metrics.csv").is_file() and list((broken / "csv").glob("resumed_*/metrics.csv"))


def test_resume_refuses_to_switch_groups(kitti_tree, tmp_path):
    run_dir = tmp_path / "run"
    a = train(*data_args(kitti_tree), "debug=fast", "test=false", f"hydra.run.dir={run_dir}")
    assert a.returncode == 0, a.stderr[-2000:]
    b = train(f"resume={run_dir}", "discretization=ud")
    assert b.returncode != 0 and "cannot switch the config group 'discretization'" in b.stderr
