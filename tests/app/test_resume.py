"""Long runs that survive their life: signals (real ones, to real subprocesses), resume that is exact,
resume that extends a finished run, falls back from a damaged checkpoint, applies an lr override
and keeps the results of a resume that trains nothing (CPU, deterministic, tiny config)."""

from __future__ import annotations

import json
import os
import signal

import pytest
import torch

from depthbins.app.rundir import LOCK_FILE, read_holder
from tests.app.helpers import data_args, status, train

pytestmark = pytest.mark.slow

# 10 training lines / batch 2 = 5 steps per epoch; 8 steps = an epoch and a half; a checkpoint every 2,
# of which the newest step_*.ckpt is kept (each full state is ~0.3 GB; the fallback needs one)
COMMON = [
    "debug=fast", "test=false", "data.limit_train=10", "trainer.max_steps=8", "trainer.max_epochs=5",
    "++trainer.limit_val_batches=0", "trainer.deterministic=true", "callbacks.last_checkpoint.every_n_train_steps=2",
    "callbacks.step_checkpoint.save_top_k=1", "model.scheduler.milestones=[1]",
]


def _ckpt(run_dir, name="last.ckpt"):
    return torch.load(run_dir / "checkpoints" / name, map_location="cpu", weights_only=True)  # plain values only


def _assert_same_state(ref, res):
    assert res["global_step"] == ref["global_step"] and res["epoch"] == ref["epoch"]
    for key, value in ref["state_dict"].items():
        assert torch.equal(value, res["state_dict"][key]), key
    for s_ref, s_res in zip(ref["optimizer_states"][0]["state"].values(), res["optimizer_states"][0]["state"].values()):
        assert torch.equal(s_ref["exp_avg"], s_res["exp_avg"]) and torch.equal(s_ref["exp_avg_sq"], s_res["exp_avg_sq"])
    assert ref["lr_schedulers"][0]["last_epoch"] == res["lr_schedulers"][0]["last_epoch"]


@pytest.fixture(scope="module")
def reference(kitti_tree, module_dir):
    """The uninterrupted 8-step run's last state."""
    run_dir = module_dir / "full"
    out = train(*data_args(kitti_tree), *COMMON, f"hydra.run.dir={run_dir}")
    assert out.returncode == 0, out.stderr[-3000:]
    assert [p.name for p in (run_dir / "checkpoints").glob("last*")] == ["last.ckpt"]  # one owner, no last-v1
    return _ckpt(run_dir)


@pytest.mark.parametrize("sig, code", [("SIGKILL", -signal.SIGKILL), ("SIGTERM", 143), ("SIGINT", 130), ("SIGUSR1", 138), ("SIGUSR2", 140)])
def test_signal_then_resume_equals_uninterrupted(sig, code, reference, kitti_tree, tmp_path):
    broken = tmp_path / "broken"
    kill = ["+callbacks.kill._target_=depthbins.lightning.callbacks.SignalAtStep", "+callbacks.kill.step=3", f"+callbacks.kill.signal={sig}"]
    b = train(*data_args(kitti_tree), *COMMON, f"hydra.run.dir={broken}", *kill)
    assert b.returncode == code, (b.returncode, b.stderr[-3000:])
    if sig == "SIGKILL":
        # killed after step 3, before its checkpoint: the last complete one is step 2, and the run
        # never got to record an end; the lock file still names the dead process
        assert _ckpt(broken)["global_step"] == 2 and status(broken)["status"] == "running"
        holder = read_holder(broken / LOCK_FILE)["pid"]
        with pytest.raises(ProcessLookupError):
            os.kill(holder, 0)
    else:
        # a scheduler's signal: the state of step 3 is saved at the step boundary, the run says so
        assert _ckpt(broken)["global_step"] == 3
        record = status(broken)
        assert record["status"] == "interrupted" and record["signal"] == sig and record["global_step"] == 3
        assert f"stopped by {sig}" in b.stdout + b.stderr and f"resume={broken}" in b.stdout + b.stderr
    c = train(f"resume={broken}")  # a stale lock (SIGKILL) is no obstacle: the kernel released it
    assert c.returncode == 0, c.stderr[-3000:]
    assert status(broken)["status"] == "completed"
    _assert_same_state(reference, _ckpt(broken))
    # the same run directory, the original config kept, one last.ckpt
    assert (broken / ".hydra" / "config.yaml").is_file() and list((broken / ".hydra").glob("resumed_*"))
    assert [p.name for p in (broken / "checkpoints").glob("last*")] == ["last.ckpt"]
    # the first attempt's CSV log is kept; the resumed one writes beside it
    assert (broken / "csv" / "metrics.csv").is_file() and list((broken / "csv").glob("resumed_*/metrics.csv"))


@pytest.mark.parametrize("first_stop", [["trainer.max_steps=4"], ["trainer.max_steps=-1", "trainer.max_epochs=1"]], ids=["mid_epoch", "epoch_end"])
def test_resume_extends_a_finished_run_exactly_and_keeps_results_when_nothing_is_left(first_stop, reference, kitti_tree, tmp_path):
    run = tmp_path / "run"
    keys = tuple(a.split("=")[0] for a in first_stop)
    first = train(*data_args(kitti_tree), *[c for c in COMMON if not c.startswith(keys)], *first_stop, f"hydra.run.dir={run}")
    assert first.returncode == 0, first.stderr[-3000:]
    assert _ckpt(run)["global_step"] == (4 if first_stop == ["trainer.max_steps=4"] else 5)
    longer = train(f"resume={run}", "trainer.max_steps=8", "trainer.max_epochs=5")  # parsed as Hydra parses them: ints
    assert longer.returncode == 0, longer.stderr[-3000:]
    _assert_same_state(reference, _ckpt(run))
    metrics = (run / "metrics.json").read_text()
    assert json.loads(metrics)["global_step"] == 8
    again = train(f"resume={run}")
    assert again.returncode == 0, again.stderr[-3000:]
    assert "nothing to train" in again.stdout + again.stderr
    assert (run / "metrics.json").read_text() == metrics and status(run)["status"] == "completed"


def test_resume_extends_epochs_falls_back_from_a_damaged_checkpoint_and_applies_lr(kitti_tree, tmp_path):
    run = tmp_path / "run"
    args = [c for c in COMMON if not c.startswith(("trainer.max_steps", "trainer.max_epochs"))]
    first = train(*data_args(kitti_tree), *args, "trainer.max_steps=-1", "trainer.max_epochs=1", f"hydra.run.dir={run}")
    assert first.returncode == 0, first.stderr[-3000:]
    assert _ckpt(run)["global_step"] == 5
    # the newest checkpoint is damaged (a node died while copying it, say): resume uses step 4
    last = run / "checkpoints" / "last.ckpt"
    last.write_bytes(last.read_bytes()[: last.stat().st_size // 2])
    more = train(f"resume={run}", "trainer.max_epochs=2", "model.optimizer.lr=5e-5")
    assert more.returncode == 0, more.stderr[-3000:]
    log = more.stdout + more.stderr
    assert "skipped last.ckpt" in log and "from step_00000004.ckpt (step 4)" in log
    state = _ckpt(run)
    assert state["global_step"] == 10 and state["epoch"] == 1  # epoch 1 was trained, not skipped
    group = state["optimizer_states"][0]["param_groups"][0]
    # the new base rate, with the scheduler's decay (×0.1 after epoch 1) kept
    assert group["initial_lr"] == pytest.approx(5e-5) and group["lr"] == pytest.approx(5e-6)
    assert [p.name for p in (run / "checkpoints").glob("last*")] == ["last.ckpt"]


def test_resume_refuses_what_would_make_another_run(kitti_tree, tmp_path):
    run_dir = tmp_path / "run"
    a = train(*data_args(kitti_tree), "debug=fast", "test=false", f"hydra.run.dir={run_dir}")
    assert a.returncode == 0, a.stderr[-2000:]
    before = (run_dir / "status.json").read_text()
    b = train(f"resume={run_dir}", "discretization=ud")
    assert b.returncode != 0 and "cannot switch the config group 'discretization'" in b.stderr
    c = train(f"resume={run_dir}", "bins=16")
    assert c.returncode != 0 and "bins is part of what the run is" in c.stderr
    assert (run_dir / "status.json").read_text() == before  # a refused resume leaves the run's record alone


def test_resume_of_a_directory_that_is_not_a_run_writes_nothing(tmp_path):
    folder = tmp_path / "just_a_folder"
    folder.mkdir()
    (folder / "notes.txt").write_text("mine")
    out = train(f"resume={folder}")
    assert out.returncode == 1 and "is not a depthbins run directory" in out.stderr
    assert sorted(p.name for p in folder.iterdir()) == ["notes.txt"]


def test_resume_without_any_checkpoint_says_it_starts_again(kitti_tree, tmp_path):
    broken = tmp_path / "broken"
    kill = ["+callbacks.kill._target_=depthbins.lightning.callbacks.SignalAtStep", "+callbacks.kill.step=1"]
    b = train(*data_args(kitti_tree), *COMMON, "trainer.max_steps=3", f"hydra.run.dir={broken}", *kill)
    assert b.returncode == -signal.SIGKILL and not list((broken / "checkpoints").glob("*.ckpt"))
    c = train(f"resume={broken}")
    assert c.returncode == 0, c.stderr[-3000:]
    assert "has no intact full-state checkpoint; the run starts again from step 0" in c.stdout + c.stderr
    assert _ckpt(broken)["global_step"] == 3 and status(broken)["resumed_from"] is None


def test_resume_into_another_directory_is_refused_and_writes_nothing(kitti_tree, tmp_path):
    a, b, empty = tmp_path / "a", tmp_path / "b", tmp_path / "empty"
    for run in (a, b):
        out = train(*data_args(kitti_tree), "debug=fast", "test=false", f"hydra.run.dir={run}")
        assert out.returncode == 0, out.stderr[-2000:]
    files = {run: {p: p.stat().st_mtime_ns for p in run.rglob("*") if p.is_file() and p.name != LOCK_FILE} for run in (a, b)}
    for target in (b, empty):
        out = train(f"resume={a}", f"hydra.run.dir={target}", "trainer.max_steps=4")
        assert out.returncode == 1 and f"resume={a} continues that run in its own directory" in out.stderr, out.stderr[-2000:]
    assert not empty.exists()
    for run in (a, b):
        assert files[run] == {p: p.stat().st_mtime_ns for p in run.rglob("*") if p.is_file() and p.name != LOCK_FILE}


def test_an_extension_survives_a_stop_and_the_checkpoint_records_the_config_that_trained(reference, kitti_tree, tmp_path):
    # a run of 4 steps extended to 8 and stopped at 7: the record says max_steps=8 and a plain resume finishes it
    kill = ["+callbacks.kill._target_=depthbins.lightning.callbacks.SignalAtStep", "+callbacks.kill.step=7", "+callbacks.kill.signal=SIGTERM"]
    run2 = tmp_path / "run2"
    first = train(*data_args(kitti_tree), *[c for c in COMMON if not c.startswith("trainer.max_steps")], "trainer.max_steps=4",
                  f"hydra.run.dir={run2}", *kill)
    assert first.returncode == 0, first.stderr[-3000:]
    stopped = train(f"resume={run2}", "trainer.max_steps=8")
    assert stopped.returncode == 143, stopped.stderr[-3000:]
    state = _ckpt(run2)
    assert state["global_step"] == 7 and state["depthbins_config"]["trainer"]["max_steps"] == 8
    assert {"key": "trainer.max_steps", "value": 8} in state["depthbins_resume_overrides"]
    again = train(f"resume={run2}")
    assert again.returncode == 0 and "nothing to train" not in again.stdout + again.stderr, again.stderr[-3000:]
    assert status(run2)["status"] == "completed"
    _assert_same_state(reference, _ckpt(run2))


def test_resume_keeps_the_model_and_accepts_the_runs_own_values_restated(kitti_tree, tmp_path):
    run = tmp_path / "run"
    args = [*data_args(kitti_tree), "debug=fast", "test=false", "bins=8"]
    first = train(*args, f"hydra.run.dir={run}")
    assert first.returncode == 0, first.stderr[-2000:]
    for change, says in (("max_depth=50", "max_depth is part of what the run is"), ("min_depth=1", "min_depth is part of what the run is"),
                         ("data=synthetic", "cannot switch the config group 'data' of an existing run (it was composed with data=kitti)")):
        out = train(f"resume={run}", change)
        assert out.returncode != 0 and says in out.stderr, (change, out.stderr[-2000:])
    same = train(f"resume={run}", *args, "max_depth=100.0", "trainer.max_steps=3")  # the original command, resume= appended
    assert same.returncode == 0, same.stderr[-2000:]
    assert _ckpt(run)["global_step"] == 3 and _ckpt(run)["depthbins_config"]["max_depth"] == 100.0


def test_a_killed_trainer_frees_its_directory_even_while_its_loader_worker_lives(tmp_path):
    """The lock is this process's: a forked child (a DataLoader worker) drops its copy at once."""
    import subprocess
    import sys
    import time

    from depthbins.app.rundir import RunLock, RunLocked

    folder = tmp_path / "run"
    script = (
        "import os, sys, time, multiprocessing as mp\n"
        "from depthbins.app.rundir import RunLock\n"
        f"lock = RunLock({str(folder)!r}).acquire()\n"
        "ctx = mp.get_context('fork')\n"
        "ready = ctx.Event()\n"
        "def work():\n"
        "    ready.set()\n"  # the fork hooks have run in the child by now (a loaded machine may not have scheduled it yet at start())
        "    time.sleep(60)\n"
        "child = ctx.Process(target=work, daemon=False)\n"
        "child.start()\n"
        "assert ready.wait(60)\n"
        "print(child.pid, flush=True)\n"
        "time.sleep(60)\n"
    )
    parent = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE, text=True)
    child_pid = int(parent.stdout.readline())
    try:
        with pytest.raises(RunLocked, match=f"pid {parent.pid}"):
            RunLock(folder).acquire()
        parent.kill()
        parent.wait(timeout=30)
        os.kill(child_pid, 0)  # the orphaned worker still lives
        t0 = time.time()
        lock = RunLock(folder).acquire()  # and the directory is free at once
        assert time.time() - t0 < 1
        lock.release()
    finally:
        try:
            os.kill(child_pid, signal.SIGKILL)
        except ProcessLookupError:
            pass


def test_a_signal_during_validation_lets_the_validation_finish_and_log_its_metrics(kitti_tree, tmp_path):
    run = tmp_path / "run"
    args = [c for c in COMMON if not c.startswith(("++trainer.limit_val_batches", "trainer.max_steps", "trainer.max_epochs"))]
    kill = ["+callbacks.kill._target_=depthbins.lightning.callbacks.SignalAtStep", "+callbacks.kill.step=5",
            "+callbacks.kill.signal=SIGUSR1", "+callbacks.kill.during=validation"]
    b = train(*data_args(kitti_tree), *args, "trainer.max_steps=-1", "trainer.max_epochs=2", "++trainer.limit_val_batches=2",
              "data.eval_batch_size=1", f"hydra.run.dir={run}", *kill)
    assert b.returncode == 138, b.stderr[-3000:]
    record = status(run)
    assert record["status"] == "interrupted" and record["global_step"] == 5
    import csv

    with open(run / "csv" / "metrics.csv") as f:
        rows = list(csv.DictReader(f))
    assert any(r.get("val/loss") and r.get("val/abs_rel") for r in rows), rows  # epoch 0's validation, whole, before the stop
    c = train(f"resume={run}")
    assert c.returncode == 0, c.stderr[-3000:]
    assert status(run)["status"] == "completed" and _ckpt(run)["global_step"] == 10
