"""Every entry point that rebuilds from a file refuses a config gadget, naming the key, and runs nothing:
depthbins-eval, -predict, -eval-pose, fine-tuning from ``ckpt_path=`` and ``resume=`` of a run folder
from elsewhere (the notebooks' loader is in ``tests/test_safe_config.py``)."""

from __future__ import annotations

import shutil

import numpy as np
import pytest
import torch
import yaml

from tests.app import warm
from tests.app.helpers import BIN, data_args, env, train
from tests.test_safe_config import gadget

pytestmark = pytest.mark.slow

KEY = "model.depth_net.weights_path._target_='torch.load'"


@pytest.fixture(scope="module")
def trained(kitti_tree, tmp_path_factory):
    run_dir = tmp_path_factory.mktemp("trust") / "run"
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


@pytest.mark.parametrize("cmd", ["depthbins-eval", "depthbins-predict", "depthbins-eval-pose"])
def test_eval_predict_and_eval_pose_refuse_the_gadget(cmd, evil_ckpt, tmp_path):
    image = tmp_path / "frame.png"
    import cv2

    cv2.imwrite(str(image), np.zeros((64, 192, 3), np.uint8))
    extra = {"depthbins-eval": [], "depthbins-predict": [f"input={image}"],
             "depthbins-eval-pose": [f"data.root={tmp_path}", f"data.split_dir={tmp_path}"]}[cmd]
    out = _run(cmd, f"ckpt_path={evil_ckpt}", *extra)
    assert out.returncode != 0
    assert KEY in out.stderr and "never chooses the code that runs" in out.stderr, out.stderr[-2000:]
    assert not (tmp_path / "frame_depth").exists()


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
