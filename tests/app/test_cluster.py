"""Sweeps through submitit (hydra/launcher=local, the SLURM path on this machine): a time limit
shorter than the run warns each job, which saves, is requeued into its own run and finishes as an
uninterrupted run would; and what is refused before anything is submitted."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import time

import pytest
import torch

from tests.app import warm
from tests.app.helpers import BIN, data_args, env, status, train

pytestmark = pytest.mark.slow

COMMON = ["debug=fast", "test=false", "trainer.max_steps=16", "trainer.max_epochs=200", "++trainer.limit_val_batches=0", "trainer.deterministic=true",
          "callbacks.last_checkpoint.every_n_train_steps=1000", "callbacks.epoch_checkpoint=null", "model.scheduler.milestones=[4]"]


def _ckpt(run_dir):
    return torch.load(run_dir / "checkpoints" / "last.ckpt", map_location="cpu", weights_only=True)


def test_a_local_executor_sweep_is_warned_saves_requeues_into_its_run_and_ends_as_an_uninterrupted_run(kitti_tree, tmp_path):
    """The scheduler's warning is submitit's SIGUSR2. submitit's local executor sends it 30 s before a
    time limit of whole minutes, and on two busy cores a process can take longer than that to start.
    So the test sends the same signal to each job process a few seconds into its run; from there on
    the path is the time limit's (save, hand over to submitit, requeue, resume)."""
    sweep = tmp_path / "sweep"
    cmd = [str(BIN / "depthbins-train"), "-m", *data_args(kitti_tree), *COMMON, "seed=0,1", "hydra/launcher=local", "hydra.launcher.timeout_min=10",
           "hydra.launcher.max_num_timeout=3", f"hydra.sweep.dir={sweep}"]
    sweep_process = subprocess.Popen(cmd, env=env(), stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    warned: set[str] = set()
    seen: dict[str, float] = {}
    deadline = time.time() + 600
    while sweep_process.poll() is None and time.time() < deadline:
        for job in ("0", "1"):
            record = sweep / job / "status.json"
            if job in warned or not record.is_file():
                continue
            seen.setdefault(job, time.time())
            if time.time() - seen[job] >= 4:  # into its training (each attempt trains at least one step after a warning, whenever it comes)
                os.kill(json.loads(record.read_text())["pid"], signal.SIGUSR2)
                warned.add(job)
        time.sleep(0.2)
    output = sweep_process.communicate(timeout=60)[0]
    assert sweep_process.returncode == 0, output[-3000:]
    jobs = sorted(p for p in sweep.iterdir() if p.name.isdigit())
    assert [p.name for p in jobs] == ["0", "1"] and warned == {"0", "1"}
    for job in jobs:
        record = status(job)
        assert record["status"] == "completed" and record["resumed"], record
        assert len(record["requeues"]) == 1 and record["requeues"][0]["signal"] == "SIGUSR2", record
        assert 1 <= record["requeues"][0]["step"] < 16 and record["resumed_at_step"] == record["requeues"][0]["step"], record
        assert _ckpt(job)["global_step"] == 16
    # the same job uninterrupted: the same weights and optimiser state
    reference = tmp_path / "reference"
    ref = train(*data_args(kitti_tree), *COMMON, "seed=1", f"hydra.run.dir={reference}")
    assert ref.returncode == 0, ref.stderr[-3000:]
    a, b = _ckpt(reference), _ckpt(jobs[1])
    for key, value in a["state_dict"].items():
        assert torch.equal(value, b["state_dict"][key]), key
    for s_a, s_b in zip(a["optimizer_states"][0]["state"].values(), b["optimizer_states"][0]["state"].values()):
        assert torch.equal(s_a["exp_avg"], s_b["exp_avg"]) and torch.equal(s_a["exp_avg_sq"], s_b["exp_avg_sq"])
    report = warm.run([str(BIN / "depthbins-report"), str(sweep)], env=env(), timeout=300)
    assert report.returncode == 0, report.stderr[-2000:]
    text = (sweep / "report.md").read_text()
    assert "Requeued at a time limit or pre-emption (each resumed its run):" in text
    for job in jobs:  # test=false: completed without test metrics ("no metrics"), with its requeue
        step = status(job)["requeues"][0]["step"]
        assert f"- {job.name} (seed={job.name}): no metrics, requeued 1x (at step {step})" in text


def test_a_requeued_job_killed_without_warning_resumes_from_its_newest_intact_checkpoint(kitti_tree, tmp_path):
    """A node failure (SIGKILL, then the scheduler's requeue): the directory's record names this job,
    so the restarted job resumes; another job in that directory is refused."""
    from depthbins.app.train import requeued_into
    from depthbins.config import ConfigError
    from omegaconf import OmegaConf

    run = tmp_path / "job"
    (run / "checkpoints").mkdir(parents=True)
    (run / "checkpoints" / "last.ckpt").write_bytes(b"")
    overrides = ["seed=1", "bins=8"]
    record = {"status": "running", "job_id": "4242", "overrides": overrides, "global_step": 7, "pid": 1}  # the directory's status.json
    cfg = OmegaConf.create({"resume": None, "seed": 1})
    assert requeued_into(cfg, run, overrides, "4242", record).resume == str(run)
    with pytest.raises(ConfigError, match=r"already holds a run of another job \(job 4242"):
        requeued_into(cfg, run, ["seed=2", "bins=8"], "4242", record)
    with pytest.raises(ConfigError, match="already holds a run of another job"):
        requeued_into(cfg, run, overrides, "9999", record)
    with pytest.raises(ConfigError, match="already holds a run of another job"):
        requeued_into(cfg, run, overrides, "4242", None)  # checkpoints without a record: not provably this job's
    assert requeued_into(cfg, tmp_path / "fresh", overrides, "4242", None).resume is None  # a new job directory: a new run


def test_what_the_cluster_would_refuse_is_refused_before_anything_is_submitted(kitti_tree, tmp_path):
    no_limit = train(*data_args(kitti_tree), "debug=fast", "hydra/launcher=local", "hydra.launcher.timeout_min=null", "seed=0,1",
                     f"hydra.sweep.dir={tmp_path / 'a'}", multirun=True)
    assert no_limit.returncode != 0 and "asks for requeues at the time limit, but hydra.launcher.timeout_min=None sets none" in no_limit.stderr
    assert not (tmp_path / "a" / ".submitit").exists()
    multinode = train(*data_args(kitti_tree), "hydra/launcher=local", "trainer=multinode", "seed=0,1",
                      f"hydra.sweep.dir={tmp_path / 'b'}", multirun=True)
    assert multinode.returncode != 0 and "trainer=multinode takes its nodes and devices from SLURM" in multinode.stderr


def test_the_ranks_of_an_srun_world_share_one_run_and_rank_zero_keeps_its_records(monkeypatch, tmp_path):
    from omegaconf import OmegaConf

    from depthbins.app.ddp import child_command
    from depthbins.app.rundir import launched_rank, run_member, run_stamp
    from depthbins.app.train import follow_rank_zero

    for key in ("SLURM_NTASKS", "SLURM_PROCID", "SLURM_JOB_ID", "SLURM_STEP_ID", "SLURM_JOB_NAME", "RANK", "WORLD_SIZE", "DEPTHBINS_RUN_LOCK"):
        monkeypatch.delenv(key, raising=False)
    assert launched_rank() == 0 and not run_member(tmp_path) and run_stamp().count("_") == 2  # <date>_<time>_<token>
    monkeypatch.setenv("RANK", "1")
    monkeypatch.setenv("WORLD_SIZE", "2")
    assert launched_rank() == 1 and run_member(tmp_path)  # torchrun's rank 1
    monkeypatch.delenv("RANK")
    monkeypatch.setenv("SLURM_NTASKS", "4")
    monkeypatch.setenv("SLURM_NTASKS_PER_NODE", "2")
    monkeypatch.setenv("SLURM_PROCID", "3")
    monkeypatch.setenv("SLURM_JOB_ID", "777")
    monkeypatch.setenv("SLURM_STEP_ID", "2")
    assert launched_rank() == 3 and run_member(tmp_path) and run_stamp() == "slurm-777.2"
    monkeypatch.delenv("SLURM_STEP_ID")  # a batch script's own line, not an srun step: a directory of its own
    assert run_stamp().count("_") == 2
    monkeypatch.setenv("SLURM_JOB_NAME", "interactive")  # Lightning's "launch the processes yourself" escape: not an srun world
    assert launched_rank() == 0
    # a non-zero rank of a requeued sweep job resumes when the job's directory holds checkpoints
    cfg = OmegaConf.create({"resume": None, "seed": 1})
    assert follow_rank_zero(cfg, tmp_path).resume is None
    (tmp_path / "checkpoints").mkdir()
    (tmp_path / "checkpoints" / "last.ckpt").write_bytes(b"")
    assert follow_rank_zero(cfg, tmp_path).resume == str(tmp_path)
    # the DDP children of a requeued job resume with it (its command line does not say resume=)
    cmd = child_command(["hydra/launcher=local", "hydra.launcher.timeout_min=5", "seed=1"], "/sweep/1", 1, resume="/sweep/1")
    assert cmd[1:] == ["-m", "depthbins.cli.train", "seed=1", "resume=/sweep/1", "hydra.run.dir=/sweep/1", "hydra.job.name=train_ddp_process_1",
                       "hydra.output_subdir=null"]
    assert "resume=/sweep/1" not in child_command(["seed=1"], "/sweep/1", 1)
