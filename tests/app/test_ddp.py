"""DDP on the CPU (gloo): two processes on one node, two "nodes" of one process each (an ``srun``
world, emulated with SLURM's environment on this machine), and DDP inside a multirun."""

from __future__ import annotations

import json
import socket
import subprocess

import pytest
import torch

from depthbins.app.rundir import LOCK_FILE, read_holder
from tests.app.helpers import BIN, data_args, env, status, train

pytestmark = pytest.mark.slow

#: 6 steps of a 2-rank world (3 per epoch on the tiny tree), a checkpoint every 2
STEPS = ["debug=fast", "trainer.accelerator=cpu", "trainer.max_steps=6", "trainer.max_epochs=4", "trainer.deterministic=true",
         "++trainer.limit_val_batches=1", "callbacks.last_checkpoint.every_n_train_steps=2", "callbacks.epoch_checkpoint=null"]


def _ckpt(run_dir):
    return torch.load(run_dir / "checkpoints" / "last.ckpt", map_location="cpu", weights_only=True)


@pytest.fixture(scope="module")
def one_node(kitti_tree, module_dir):
    """``trainer=ddp``: Lightning starts the second process itself; 6 steps, then the test split."""
    run_dir = module_dir / "run"
    out = train(*data_args(kitti_tree), *STEPS, "trainer=ddp", f"hydra.run.dir={run_dir}", timeout=900)
    assert out.returncode == 0, out.stderr[-3000:]
    return run_dir, out.stdout + out.stderr  # the job's log lines go to stdout, Python warnings to stderr


def test_ddp_two_processes_on_cpu(one_node):
    run_dir, log = one_node
    assert status(run_dir)["status"] == "completed"
    assert "test/abs_rel" in json.loads((run_dir / "metrics.json").read_text())["metrics"]
    assert "GLOBAL_RANK: 1, MEMBER: 2/2" in log, log[-3000:]
    assert "sync_dist=True" not in log  # epoch metrics are torchmetrics, reduced across ranks already
    assert _ckpt(run_dir)["global_step"] == 6


def _srun(kitti_tree, *overrides, port: int, timeout: int = 900) -> list[subprocess.CompletedProcess]:
    """What ``srun --nodes 2 --ntasks-per-node 1 depthbins-train trainer=multinode …`` starts: the same
    command twice, each process with its task's SLURM variables, on the loopback address."""
    procs = []
    for rank in range(2):
        slurm = {"SLURM_JOB_ID": "4242", "SLURM_JOB_NAME": "depthbins", "SLURM_NNODES": "2", "SLURM_NTASKS_PER_NODE": "1", "SLURM_NTASKS": "2",
                 "SLURM_PROCID": str(rank), "SLURM_STEP_ID": "0", "SLURM_LOCALID": "0", "SLURM_NODEID": str(rank), "SLURM_NODELIST": "127.0.0.1",
                 "MASTER_ADDR": "127.0.0.1", "MASTER_PORT": str(port)}
        cmd = [str(BIN / "depthbins-train"), *data_args(kitti_tree), *STEPS, "trainer=multinode", *overrides]
        procs.append(subprocess.Popen(cmd, env=dict(env(), **slurm), stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True))
    outs = []
    for proc in procs:
        stdout, _ = proc.communicate(timeout=timeout)
        outs.append(subprocess.CompletedProcess(proc.args, proc.returncode, stdout, ""))
    return outs


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_two_nodes_stop_together_resume_and_train_the_steps_of_one_node(one_node, kitti_tree, tmp_path):
    """Two "nodes" of one process each: SIGTERM reaches only node 1 at step 3; both save and stop at
    that step boundary; ``resume=`` on both continues; the last state equals one node with two
    processes (the same world: two ranks of batch 2, one all-reduce per step) to round-off. Both
    ranks find one default directory (named for the SLURM job and step); rank zero alone holds the
    lock and writes the run's records."""
    logs = tmp_path / "logs"
    run_dir = logs / "train" / "runs" / "slurm-4242.0"
    kill = ["+callbacks.kill._target_=depthbins.lightning.callbacks.SignalAtStep", "+callbacks.kill.step=3", "+callbacks.kill.signal=SIGTERM",
            "+callbacks.kill.rank=1"]
    first = _srun(kitti_tree, f"paths.log_dir={logs}", *kill, port=_free_port())
    assert [o.returncode for o in first] == [143, 143], [o.stdout[-2000:] for o in first]
    assert "GLOBAL_RANK: 1, MEMBER: 2/2" in first[1].stdout, first[1].stdout[-3000:]
    assert [p.name for p in run_dir.parent.iterdir()] == [run_dir.name]
    record = status(run_dir)
    assert record["status"] == "interrupted" and record["global_step"] == 3, record
    assert _ckpt(run_dir)["global_step"] == 3
    assert sorted(p.name for p in (run_dir / ".hydra").iterdir()) == ["config.yaml", "hydra.yaml", "overrides.yaml"]
    second = _srun(kitti_tree, f"resume={run_dir}", port=_free_port())
    assert [o.returncode for o in second] == [0, 0], [o.stdout[-2000:] for o in second]
    record = status(run_dir)
    assert record["status"] == "completed" and record["resumed_at_step"] == 3, record
    assert read_holder(run_dir / LOCK_FILE)["pid"] == record["pid"]  # rank zero's: node 1 took no lock
    assert len(list((run_dir / ".hydra").glob("resumed_*"))) == 1  # one resumed config, rank zero's
    reference, resumed = _ckpt(one_node[0]), _ckpt(run_dir)
    assert resumed["global_step"] == reference["global_step"] == 6
    for key, value in reference["state_dict"].items():
        torch.testing.assert_close(resumed["state_dict"][key], value, rtol=1e-5, atol=1e-6, msg=key)
    for s_ref, s_res in zip(reference["optimizer_states"][0]["state"].values(), resumed["optimizer_states"][0]["state"].values()):
        torch.testing.assert_close(s_res["exp_avg_sq"], s_ref["exp_avg_sq"], rtol=1e-5, atol=1e-9)


def test_multinode_outside_slurm_is_refused_before_anything_is_written(kitti_tree, tmp_path):
    run_dir = tmp_path / "run"
    out = train(*data_args(kitti_tree), "debug=fast", "trainer=multinode", f"hydra.run.dir={run_dir}")
    assert out.returncode == 1 and "trainer=multinode takes its nodes and devices from SLURM's environment" in out.stderr, out.stderr[-2000:]
    assert not run_dir.exists()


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
