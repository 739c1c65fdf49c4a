"""Sweeps through submitit (hydra/launcher=local, the SLURM path on this machine): a time limit
shorter than the run, enforced by the executor, warns each job, which saves, is requeued into its own
run as often as it takes and finishes as an uninterrupted run would; a killed job leaves none of the
others running without the sweep; and what is refused before anything is submitted."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import time
from pathlib import Path

import pytest
import torch

from tests.app import warm
from tests.app.helpers import BIN, data_args, env, status, train

pytestmark = pytest.mark.slow

COMMON = ["debug=fast", "test=false", "trainer.max_steps=16", "trainer.max_epochs=200", "++trainer.limit_val_batches=0", "trainer.deterministic=true",
          "callbacks.last_checkpoint.every_n_train_steps=1000", "callbacks.epoch_checkpoint=null", "model.scheduler.milestones=[4]"]


def _ckpt(run_dir):
    return torch.load(run_dir / "checkpoints" / "last.ckpt", map_location="cpu", weights_only=True)


def test_a_local_executor_sweep_reaches_its_limit_requeues_into_its_run_and_a_killed_job_orphans_none(kitti_tree, tmp_path):
    """The executor enforces the limit itself: a 1-minute limit with its SIGUSR2 warning 20 s before
    it (``signal_delay_s``), steps of at least a second (``SlowSteps``, so that how many steps an
    attempt trains hardly depends on the machine's load) and more of them than one attempt makes.
    Job 1 is warned, saves, is requeued into its run as often as it takes and ends as an
    uninterrupted run would; job 0 is SIGKILLed (a node failure the local executor does not
    requeue): the sweep waits for job 1 before it reports job 0 by name."""
    sweep = tmp_path / "sweep"
    steps = ["trainer.max_steps=16"]  # an attempt trains ~12 of them idle, ~8 on a loaded machine
    slow = ["+callbacks.slow._target_=depthbins.lightning.callbacks.SlowSteps", "+callbacks.slow.seconds=2.0"]
    cmd = [str(BIN / "depthbins-train"), "-m", *data_args(kitti_tree), *COMMON, *steps, *slow, "seed=0,1", "hydra/launcher=local",
           "hydra.launcher.timeout_min=1", "hydra.launcher.signal_delay_s=20", "hydra.launcher.max_num_timeout=12", f"hydra.sweep.dir={sweep}"]
    sweep_process = subprocess.Popen(cmd, env=env(), stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    killed = None
    deadline = time.time() + 900
    while sweep_process.poll() is None and time.time() < deadline:
        record = sweep / "0" / "status.json"
        if killed is None and record.is_file():
            killed = json.loads(record.read_text())["pid"]
            os.kill(killed, signal.SIGKILL)
        time.sleep(0.2)
    output = sweep_process.communicate(timeout=60)[0]
    assert sweep_process.returncode != 0 and killed is not None, output[-3000:]
    assert "1 of 2 jobs of the sweep" in output and "ended without a result (the others finished): job" in output and "seed=0" in output, output[-3000:]
    done = status(sweep / "1")
    assert done["status"] == "completed" and done["resumed"] and _ckpt(sweep / "1")["global_step"] == 16, done
    at = [r["step"] for r in done["requeues"]]
    # a warning that comes after the last step, before the attempt exits, requeues it at 16 (the next attempt completes at once)
    assert at and all(r["signal"] == "SIGUSR2" for r in done["requeues"]) and at == sorted(at) and 1 <= at[0] and at[-1] <= 16, done
    assert done["resumed_at_step"] == at[-1], done
    # the same job uninterrupted: the same weights and optimiser state
    reference = tmp_path / "reference"
    ref = train(*data_args(kitti_tree), *COMMON, *steps, "seed=1", f"hydra.run.dir={reference}")
    assert ref.returncode == 0, ref.stderr[-3000:]
    a, b = _ckpt(reference), _ckpt(sweep / "1")
    for key, value in a["state_dict"].items():
        assert torch.equal(value, b["state_dict"][key]), key
    for s_a, s_b in zip(a["optimizer_states"][0]["state"].values(), b["optimizer_states"][0]["state"].values()):
        assert torch.equal(s_a["exp_avg"], s_b["exp_avg"]) and torch.equal(s_a["exp_avg_sq"], s_b["exp_avg_sq"])
    report = warm.run([str(BIN / "depthbins-report"), str(sweep)], env=env(), timeout=300)
    assert report.returncode == 0, report.stderr[-2000:]
    text = (sweep / "report.md").read_text()
    assert "Requeued at a time limit or pre-emption (each resumed its run):" in text
    assert f"- 1 (seed=1): no metrics, requeued {len(at)}x (at step{'s' if len(at) > 1 else ''} {', '.join(map(str, at))})" in text, text


def test_the_local_controller_honours_max_num_timeout_and_shares_the_cores(monkeypatch):
    """submitit's own local controller stops after 6 attempts whatever max_num_timeout says; depthbins'
    takes max_num_timeout + 1, warns signal_delay_s before the limit and gives each job its share of the cores."""
    from depthbins.app.launchers import ATTEMPTS_ENV, _start_local_controller

    seen = {}
    monkeypatch.setattr(subprocess, "Popen", lambda cmd, **kw: seen.update(cmd=cmd, env=kw["env"]) or "process")
    monkeypatch.delenv("OMP_NUM_THREADS", raising=False)
    assert _start_local_controller(21, 1, 45)(Path("/sweep/.submitit/1"), "python -m job", timeout_min=1) == "process"
    assert seen["cmd"][1:] == ["-m", "depthbins.app.launchers", "/sweep/.submitit/1"]
    env_ = seen["env"]
    assert env_[ATTEMPTS_ENV] == "21" and env_["OMP_NUM_THREADS"] == "1" and env_["SUBMITIT_LOCAL_TIMEOUT_S"] == "60"
    assert env_["SUBMITIT_LOCAL_SIGNAL_DELAY_S"] == "45" and env_["SUBMITIT_EXECUTOR"] == "local" and env_["SUBMITIT_LOCAL_COMMAND"] == "python -m job"
    monkeypatch.setenv("OMP_NUM_THREADS", "3")  # the user's choice stands
    _start_local_controller(21, 1)(Path("/f"), "cmd")
    assert seen["env"]["OMP_NUM_THREADS"] == "3" and seen["env"]["SUBMITIT_LOCAL_SIGNAL_DELAY_S"] == "30"


def test_a_sweep_names_every_job_without_a_result_after_all_have_ended(tmp_path):
    from depthbins.app.launchers import SweepIncomplete, collect_results

    class Job:
        def __init__(self, job_id, result=None, error=None):
            self.job_id, self.result, self.error, self.asked = job_id, result, error, False

        def results(self):
            self.asked = True
            if self.error:
                raise RuntimeError(self.error)
            return [self.result]

    jobs = [Job("7", error="Job 7 has not produced any output (state: FINISHED)\nmore"), Job("8", "ok"), Job("9", error="killed")]
    with pytest.raises(SweepIncomplete, match=r"2 of 3 jobs .* job 7 \(seed=0\): Job 7 has not produced any output .*; job 9 \(seed=2\): killed"):
        collect_results(jobs, [["seed=0"], ["seed=1"], ["seed=2"]], tmp_path)
    assert all(j.asked for j in jobs)  # every job waited for, the failed first one included
    assert collect_results([Job("8", "ok")], [["seed=1"]], tmp_path) == ["ok"]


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
    late = train(*data_args(kitti_tree), "debug=fast", "hydra/launcher=local", "hydra.launcher.timeout_min=1", "hydra.launcher.signal_delay_s=60",
                 "seed=0,1", f"hydra.sweep.dir={tmp_path / 'c'}", multirun=True)
    assert late.returncode != 0 and "hydra.launcher.signal_delay_s=60 must be positive and shorter than the time limit (60 s)" in late.stderr
    assert not (tmp_path / "c" / ".submitit").exists()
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
