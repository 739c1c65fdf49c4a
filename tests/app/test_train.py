"""The real training entry point, end to end, on the tiny synthetic tree."""

from __future__ import annotations

import json

import pytest
import torch

from tests.app import warm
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
    log = out.stdout + out.stderr
    assert log.count("Seed set to") == 1 and "💡" not in log  # each line once, no third-party tips
    assert (run_dir / "per_image.csv").read_text().startswith("index,abs_rel,")
    assert (run_dir / "checkpoints" / "last.ckpt").is_file()
    ckpt = torch.load(run_dir / "checkpoints" / "last.ckpt", map_location="cpu", weights_only=True)
    assert ckpt["depthbins_config"]["bins"] == 8 and "KittiDataModule" in ckpt
    assert (run_dir / ".hydra" / "config.yaml").is_file()
    assert list((run_dir / "csv").glob("metrics.csv"))


def test_a_second_run_never_overwrites_a_run_directory(kitti_tree, tmp_path):
    run_dir = tmp_path / "run"
    first = train(*data_args(kitti_tree), "debug=fast", "test=false", "seed=1", f"hydra.run.dir={run_dir}")
    assert first.returncode == 0, first.stderr[-2000:]
    before = {p.relative_to(run_dir): p.stat().st_mtime_ns for p in run_dir.rglob("*") if p.is_file()}
    second = train(*data_args(kitti_tree), "debug=fast", "test=false", "seed=2", f"hydra.run.dir={run_dir}")
    assert second.returncode == 1 and "already holds a run (.hydra/config.yaml)" in second.stderr
    assert f"resume={run_dir}" in second.stderr
    # not a byte written: config, log, checkpoints and results are the first run's
    assert before == {p.relative_to(run_dir): p.stat().st_mtime_ns for p in run_dir.rglob("*") if p.is_file()}


def test_a_second_process_is_refused_while_the_first_holds_the_directory(kitti_tree, tmp_path):
    import json
    import signal
    import time

    from depthbins.app.rundir import LOCK_FILE
    from tests.app.helpers import BIN, env

    run_dir = tmp_path / "run"
    args = [*data_args(kitti_tree), "debug=fast", "test=false", "trainer.max_steps=400", "trainer.max_epochs=400", "data.limit_train=4",
            f"hydra.run.dir={run_dir}"]  # debug=fast stops after 1 epoch (2 steps): long enough to still run when signalled
    first = warm.popen([str(BIN / "depthbins-train"), *args, "seed=1"], env=env())
    try:
        deadline = time.time() + 120
        while time.time() < deadline and not (run_dir / "status.json").is_file():
            assert first.poll() is None, first.communicate()[1][-2000:]
            time.sleep(0.2)
        holder = json.loads((run_dir / LOCK_FILE).read_text())
        assert holder["pid"] == first.pid
        second = train(*args, "seed=2")
        assert second.returncode == 1
        assert f"{run_dir} is in use by another depthbins process (pid {first.pid} on {holder['host']}" in second.stderr
        assert "seed=1" in holder["command"] and "seed: 1" in (run_dir / ".hydra" / "config.yaml").read_text()
        assert first.poll() is None  # the holder trains on, untouched
    finally:
        first.send_signal(signal.SIGTERM)  # pre-emption: checkpoint, then exit 143
        first.communicate(timeout=120)
    assert first.returncode == 143 and status(run_dir)["status"] == "interrupted"


def test_wandb_offline_writes_a_run_and_keeps_its_id(kitti_tree, tmp_path):
    run_dir = tmp_path / "run"
    out = train(*data_args(kitti_tree), "debug=fast", "logger=wandb", "test=false", f"hydra.run.dir={run_dir}", "callbacks.visualize.every_n_steps=1")
    assert out.returncode == 0, out.stderr[-2000:]
    run_id = (run_dir / "wandb_run_id.txt").read_text().strip()
    assert list((run_dir / "wandb").glob(f"offline-run-*-{run_id}"))
    assert "Images sizes do not match" not in out.stderr + out.stdout  # frames and figures go to panels of their own
    panels = {p.parent.name for p in (run_dir / "wandb").glob(f"offline-run-*-{run_id}/files/media/images/*/*.png")}
    assert {"disparity", "histogram"} <= panels, panels  # media/images/<panel>/…png: disparity/0, histogram/disparity


def test_simultaneous_launches_get_their_own_default_directories(kitti_tree, tmp_path):
    from tests.app.helpers import BIN, env

    logs = tmp_path / "logs"
    cmd = [str(BIN / "depthbins-train"), *data_args(kitti_tree), "debug=fast", "test=false", f"paths.log_dir={logs}"]
    procs = [warm.popen([*cmd, f"seed={seed}"], env=env()) for seed in (1, 2)]
    for p in procs:
        _, err = p.communicate(timeout=600)
        assert p.returncode == 0, err[-2000:]
    runs = sorted((logs / "train" / "runs").iterdir())
    assert len(runs) == 2  # <time>_<token>: the same second, two directories
    seeds = sorted(int(yaml_seed(r)) for r in runs)
    assert seeds == [1, 2]
    for run_dir in runs:
        assert status(run_dir)["status"] == "completed"
        ckpt = torch.load(run_dir / "checkpoints" / "last.ckpt", map_location="cpu", weights_only=True)
        assert ckpt["depthbins_config"]["seed"] == int(yaml_seed(run_dir))


def yaml_seed(run_dir):
    import yaml

    return yaml.safe_load((run_dir / ".hydra" / "config.yaml").read_text())["seed"]


def test_wandb_online_without_a_network_falls_back_to_offline(kitti_tree, tmp_path):
    from tests.app.helpers import BIN, env

    run_dir = tmp_path / "run"
    unreachable = dict(env(), WANDB_MODE="online", WANDB_BASE_URL="http://127.0.0.1:9", WANDB_API_KEY="0" * 40)
    out = warm.run([str(BIN / "depthbins-train"), *data_args(kitti_tree), "debug=fast", "test=false", "logger=wandb",
                    "logger.wandb.mode=online", f"hydra.run.dir={run_dir}"], env=unreachable, timeout=600)
    assert out.returncode == 0, out.stderr[-3000:]
    assert "127.0.0.1:9 is unreachable" in out.stdout + out.stderr and "logging offline instead" in out.stdout + out.stderr
    assert list((run_dir / "wandb").glob("offline-run-*"))
    # no wall-clock bound here (the suite runs on loaded machines): the probe's own time limit is
    # tested below, and the message above says the probe, not wandb's retrying init, decided


def test_wandb_reachability_check_is_quick_and_says_why(monkeypatch):
    import time

    from depthbins.app.train import wandb_unreachable

    monkeypatch.setenv("WANDB_BASE_URL", "http://127.0.0.1:9")
    monkeypatch.setenv("WANDB_API_KEY", "0" * 40)
    t0 = time.time()
    assert "127.0.0.1:9 is unreachable" in wandb_unreachable(timeout=1.0)
    assert time.time() - t0 < 5
    monkeypatch.delenv("WANDB_API_KEY")
    monkeypatch.setenv("NETRC", "/nonexistent")
    monkeypatch.setenv("HOME", "/nonexistent")
    assert "no wandb API key" in wandb_unreachable(timeout=1.0)


def test_wandb_server_that_accepts_and_never_answers_is_caught_by_the_probe(monkeypatch):
    import socket
    import threading
    import time

    from depthbins.app.train import wandb_unreachable

    silent = socket.socket()
    silent.bind(("127.0.0.1", 0))
    silent.listen(4)  # the kernel completes the TCP handshake; nobody ever answers
    answering = socket.socket()
    answering.bind(("127.0.0.1", 0))
    answering.listen(4)

    def answer():
        conn, _ = answering.accept()
        conn.recv(1024)
        conn.sendall(b"HTTP/1.1 404 Not Found\r\nContent-Length: 0\r\n\r\n")
        conn.close()

    threading.Thread(target=answer, daemon=True).start()
    monkeypatch.setenv("WANDB_API_KEY", "0" * 40)
    try:
        monkeypatch.setenv("WANDB_BASE_URL", f"http://127.0.0.1:{silent.getsockname()[1]}")
        t0 = time.time()
        why = wandb_unreachable(timeout=0.5)
        assert why.startswith(f"127.0.0.1:{silent.getsockname()[1]} accepts connections but does not answer within"), why
        assert time.time() - t0 < 3
        monkeypatch.setenv("WANDB_BASE_URL", f"http://127.0.0.1:{answering.getsockname()[1]}")
        assert wandb_unreachable(timeout=2.0) is None  # any HTTP answer, even a 404, is a server that answers
    finally:
        silent.close()
        answering.close()


def test_a_rejected_config_leaves_no_run_behind_and_a_full_disk_is_said_in_words(kitti_tree, tmp_path):
    run_dir = tmp_path / "run"
    bad = train(*data_args(kitti_tree), "debug=fast", "test=false", "bins=0", f"hydra.run.dir={run_dir}")
    assert bad.returncode == 1 and "bins=0: the number of bins must be an integer >= 2; nothing was written" in bad.stderr
    assert not (run_dir / ".hydra").exists() and not (run_dir / "status.json").exists()
    full = tmp_path / "full"
    full.mkdir()
    (full / ".depthbins.lock").symlink_to("/dev/full")  # the run's first write lands on a full device
    out = train(*data_args(kitti_tree), "debug=fast", "test=false", f"hydra.run.dir={full}")
    assert out.returncode == 1 and f"no space left on the device for {full / '.depthbins.lock'}" in out.stderr, out.stderr[-2000:]
    assert "Traceback" not in out.stderr and sorted(p.name for p in full.iterdir()) == [".depthbins.lock"]
    good = train(*data_args(kitti_tree), "debug=fast", "test=false", "bins=8", f"hydra.run.dir={run_dir}")  # the corrected command
    assert good.returncode == 0, good.stderr[-2000:]
