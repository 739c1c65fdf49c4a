"""Every entry point that rebuilds from a file refuses a config gadget, naming the key, and runs nothing:
depthbins-eval, -predict, -eval-pose, -export, fine-tuning from ``ckpt_path=`` and ``resume=`` of a run
folder from elsewhere (the notebooks' loader is in ``tests/test_safe_config.py``) — a hidden
``_target_`` and an escaped interpolation alike; and a folder a file names is never written."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest
import torch
import yaml

from tests.app import warm
from tests.app.helpers import BIN, data_args, env, train
from tests.test_safe_config import escaped_gadget, gadget

pytestmark = pytest.mark.slow

KEY = "model.depth_net.weights_path._target_='torch.load'"


@pytest.fixture(scope="module")
def trained(kitti_tree, module_dir):
    run_dir = module_dir / "run"
    out = train(*data_args(kitti_tree), "debug=fast", "bins=8", "test=false", f"hydra.run.dir={run_dir}")
    assert out.returncode == 0, out.stderr[-2000:]
    return run_dir


@pytest.fixture
def marker(tmp_path):
    path = tmp_path / "PWNED"
    yield path
    assert not path.exists(), "a file from outside ran code"


@pytest.fixture
def evil_ckpt(trained, tmp_path, marker):
    ckpt = torch.load(trained / "checkpoints" / "last.ckpt", map_location="cpu", weights_only=True)
    ckpt["depthbins_config"]["model"]["depth_net"]["weights_path"] = gadget(marker)
    path = tmp_path / "shared.ckpt"
    torch.save(ckpt, path)
    return path


def _run(cmd, *args):
    return warm.run([str(BIN / cmd), *args], env=env(), timeout=300)


@pytest.fixture
def escaped_ckpt(trained, tmp_path, marker):
    """The outside probe's checkpoint: an escaped ``oc.create`` of ``numpy.load`` of a pickle."""
    ckpt = torch.load(trained / "checkpoints" / "last.ckpt", map_location="cpu", weights_only=True)
    ckpt["depthbins_config"]["model"]["depth_net"]["evil"] = escaped_gadget(tmp_path, marker)
    path = tmp_path / "escaped.ckpt"
    torch.save(ckpt, path)
    return path


ENTRY_POINTS = ["depthbins-eval", "depthbins-predict", "depthbins-eval-pose", "depthbins-export"]


def _entry_point_args(cmd, tmp_path):
    image = tmp_path / "frame.png"
    import cv2

    cv2.imwrite(str(image), np.zeros((64, 192, 3), np.uint8))
    return {"depthbins-eval": [], "depthbins-predict": [f"input={image}"], "depthbins-export": [f"output={tmp_path / 'm.pt'}", "format=torchscript"],
            "depthbins-eval-pose": [f"data.root={tmp_path}", f"data.split_dir={tmp_path}"]}[cmd]


@pytest.mark.parametrize("cmd", ENTRY_POINTS)
def test_eval_predict_eval_pose_and_export_refuse_the_gadget(cmd, evil_ckpt, tmp_path):
    out = _run(cmd, f"ckpt_path={evil_ckpt}", *_entry_point_args(cmd, tmp_path))
    assert out.returncode != 0
    assert KEY in out.stderr and "never chooses the code that runs" in out.stderr, out.stderr[-2000:]
    assert not (tmp_path / "frame_depth").exists() and not (tmp_path / "m.pt").exists()


@pytest.mark.parametrize("cmd", ENTRY_POINTS)
def test_every_entry_point_refuses_an_escaped_interpolation(cmd, escaped_ckpt, tmp_path):
    out = _run(cmd, f"ckpt_path={escaped_ckpt}", *_entry_point_args(cmd, tmp_path))
    assert out.returncode != 0
    assert "model.depth_net.evil=" in out.stderr and "holds an interpolation" in out.stderr, out.stderr[-2000:]
    assert not (tmp_path / "frame_depth").exists() and not (tmp_path / "m.pt").exists()


def test_eval_never_writes_the_cache_folder_a_checkpoint_names(trained, kitti_tree, tmp_path):
    ckpt = torch.load(trained / "checkpoints" / "last.ckpt", map_location="cpu", weights_only=True)
    outside = tmp_path / "outside_cache"
    ckpt["depthbins_config"]["data"]["cache_dir"] = str(outside)
    path = tmp_path / "cache.ckpt"
    torch.save(ckpt, path)
    out = _run("depthbins-eval", f"ckpt_path={path}", "uncertainty=none")
    assert out.returncode == 0, out.stderr[-2000:]
    assert not outside.exists()


def test_fine_tuning_from_a_shared_checkpoint_takes_only_its_weights(evil_ckpt, kitti_tree, tmp_path):
    run_dir = tmp_path / "tuned"
    out = train(*data_args(kitti_tree), "debug=fast", "bins=8", "test=false", f"ckpt_path={evil_ckpt}", f"hydra.run.dir={run_dir}")
    assert out.returncode == 0, out.stderr[-2000:]
    written = torch.load(run_dir / "checkpoints" / "last.ckpt", map_location="cpu", weights_only=True)
    assert written["depthbins_config"]["model"]["depth_net"]["weights_path"] is None  # this run's own config


def test_resume_of_a_run_folder_from_elsewhere_refuses_the_gadget(trained, tmp_path, marker):
    copy = tmp_path / "copied_run"
    shutil.copytree(trained, copy, ignore=shutil.ignore_patterns(".depthbins.lock"))
    saved = copy / ".hydra" / "config.yaml"
    cfg = yaml.safe_load(saved.read_text())
    cfg["model"]["depth_net"]["weights_path"] = gadget(marker)
    saved.write_text(yaml.safe_dump(cfg))
    before = (copy / "status.json").read_text()
    out = train(f"resume={copy}")
    assert out.returncode != 0 and KEY in out.stderr, out.stderr[-2000:]
    assert (copy / "status.json").read_text() == before


def _copied_run(trained, tmp_path):
    copy = tmp_path / "copied_run"
    shutil.copytree(trained, copy, ignore=shutil.ignore_patterns(".depthbins.lock"))
    return copy


def test_resume_of_a_run_folder_refuses_an_escaped_interpolation(trained, tmp_path, marker):
    copy = _copied_run(trained, tmp_path)
    saved = copy / ".hydra" / "config.yaml"
    cfg = yaml.safe_load(saved.read_text())
    cfg["model"]["depth_net"]["evil"] = escaped_gadget(tmp_path, marker)
    saved.write_text(yaml.safe_dump(cfg))
    before = (copy / "status.json").read_text()
    out = train(f"resume={copy}")
    assert out.returncode != 0 and "model.depth_net.evil=" in out.stderr and "never resolves twice" in out.stderr, out.stderr[-2000:]
    assert (copy / "status.json").read_text() == before


def test_resume_refuses_an_escaped_interpolation_in_a_checkpoints_override_record(trained, tmp_path, marker):
    copy = _copied_run(trained, tmp_path)
    last = copy / "checkpoints" / "last.ckpt"
    ckpt = torch.load(last, map_location="cpu", weights_only=True)
    ckpt["depthbins_resume_overrides"] = [{"key": "model.depth_net.evil", "value": escaped_gadget(tmp_path, marker)}]
    torch.save(ckpt, last)
    out = train(f"resume={copy}")
    assert out.returncode != 0 and "model.depth_net.evil=" in out.stderr, out.stderr[-2000:]


def test_resume_refuses_checkpoint_and_logger_folders_outside_the_run(trained, tmp_path):
    copy = _copied_run(trained, tmp_path)
    saved = copy / ".hydra" / "config.yaml"
    cfg = yaml.safe_load(saved.read_text())
    cfg["callbacks"]["last_checkpoint"]["dirpath"] = str(tmp_path / "outside_ckpt")
    cfg["logger"]["csv"]["save_dir"] = str(tmp_path / "outside_logs")
    saved.write_text(yaml.safe_dump(cfg))
    out = train(f"resume={copy}", "trainer.max_steps=5")
    assert out.returncode != 0, out.stderr[-2000:]
    assert "callbacks.last_checkpoint.dirpath=" in out.stderr and "logger.csv.save_dir=" in out.stderr and "would write outside" in out.stderr
    assert not (tmp_path / "outside_ckpt").exists() and not (tmp_path / "outside_logs").exists()


@pytest.fixture
def missing_weights_ckpt(trained, tmp_path):
    ckpt = torch.load(trained / "checkpoints" / "last.ckpt", map_location="cpu", weights_only=True)
    gone = [k for k in ckpt["state_dict"] if "decoder" in k][:5]
    for key in gone:
        del ckpt["state_dict"][key]
    path = tmp_path / "partial.ckpt"
    torch.save(ckpt, path)
    return path


@pytest.mark.parametrize("cmd", ["depthbins-eval", "depthbins-predict"])
def test_weights_that_do_not_fit_are_named_without_a_traceback(cmd, missing_weights_ckpt, tmp_path):
    out = _run(cmd, f"ckpt_path={missing_weights_ckpt}", *_entry_point_args(cmd, tmp_path))
    assert out.returncode == 1 and "partial.ckpt: its weights do not fit the model its config builds: 5 missing (" in out.stderr, out.stderr[-2000:]
    assert "Traceback" not in out.stderr


def test_fine_tuning_from_weights_that_do_not_fit_is_refused_naming_them(missing_weights_ckpt, kitti_tree, tmp_path):
    out = train(*data_args(kitti_tree), "debug=fast", "bins=8", "test=false", f"ckpt_path={missing_weights_ckpt}", f"hydra.run.dir={tmp_path / 'tuned'}")
    assert out.returncode == 1 and "its weights do not fit the model its config builds: 5 missing" in out.stderr, out.stderr[-2000:]
    assert "Traceback" not in out.stderr


def test_eval_pose_names_a_bad_sequence_and_a_missing_data_root(trained, tmp_path):
    ckpt = trained / "checkpoints" / "last.ckpt"
    out = _run("depthbins-eval-pose", f"ckpt_path={ckpt}", f"data.root={tmp_path}", f"data.split_dir={tmp_path}", "sequence=foo")
    assert out.returncode == 1 and "sequence='foo' must be a KITTI odometry sequence number" in out.stderr and "Traceback" not in out.stderr
    out = _run("depthbins-eval-pose", f"ckpt_path={ckpt}")
    assert out.returncode == 1 and "data.root is required" in out.stderr and "Traceback" not in out.stderr, out.stderr[-2000:]


def test_a_start_that_failed_before_training_leaves_the_folder_to_the_corrected_command(kitti_tree, tmp_path):
    run_dir = tmp_path / "run"
    bad = train(*data_args(kitti_tree), "debug=fast", "bins=8", "test=false", f"ckpt_path={tmp_path / 'absent.ckpt'}", f"hydra.run.dir={run_dir}")
    assert bad.returncode == 1 and (run_dir / "status.json").is_file(), bad.stderr[-2000:]
    good = train(*data_args(kitti_tree), "debug=fast", "bins=8", "test=false", f"hydra.run.dir={run_dir}")
    assert good.returncode == 0, good.stderr[-2000:]
    assert json.loads((run_dir / "status.json").read_text())["status"] == "completed"
    again = train(*data_args(kitti_tree), "debug=fast", "bins=8", "test=false", f"hydra.run.dir={run_dir}")  # a run that trained is kept
    assert again.returncode == 1 and "already holds a run" in again.stderr


def test_resume_refuses_to_start_over_when_its_only_checkpoints_are_damaged(trained, tmp_path):
    copy = _copied_run(trained, tmp_path)
    for extra in (copy / "checkpoints").glob("*.ckpt"):
        if extra.name != "last.ckpt":
            extra.unlink()
    last = copy / "checkpoints" / "last.ckpt"
    last.write_bytes(last.read_bytes()[: last.stat().st_size // 3])
    before = last.read_bytes()
    out = train(f"resume={copy}")
    assert out.returncode == 1 and "none of its checkpoints can continue the run (skipped last.ckpt" in out.stderr, out.stderr[-2000:]
    assert last.read_bytes() == before
