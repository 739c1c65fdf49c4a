"""Shared fixtures: tiny sizes, deterministic seeds, CPU only, one synthetic KITTI tree per session."""

from __future__ import annotations

import os
import shutil
import tempfile
from pathlib import Path

os.environ.setdefault("WANDB_MODE", "offline")
os.environ.setdefault("WANDB_SILENT", "true")

import numpy as np
import pytest
import torch

torch.set_num_threads(1)

#: The modules whose end-to-end runs take minutes, the longest single tests first. They start first
#: (each module kept whole and in its order, so module fixtures run once per worker), and with
#: ``--dist worksteal`` (Makefile) the worker that runs out of tests takes over the other's queue:
#: the two workers end together instead of one waiting minutes on the other's tail.
RUN_FIRST = (
    "tests/app/test_cluster.py", "tests/app/test_own_footage.py", "tests/app/test_readme.py", "tests/test_docs.py", "tests/app/test_mini_tables.py", "tests/app/test_ddp.py",
    "tests/app/test_resume.py", "tests/app/test_predict_eval.py", "tests/app/test_train.py", "tests/app/test_checkpoint_trust.py",
    "tests/app/test_multirun.py", "tests/app/test_notebooks.py", "tests/app/test_configs.py", "tests/app/test_metric_depth.py", "tests/test_precision.py",
    "tests/test_bench.py",
)


#: The most the suite holds on disk at once (checkpoints of ~0.3 GB each, two workers: 3.6 GB measured);
#: ``DEPTHBINS_TESTS_DISK_GB`` overrides it (0: no check).
DISK_NEEDED_GB = 4.0


def pytest_configure(config):
    """Refuse to start when the temporary folder's disk cannot hold the suite's runs: a full disk
    fails every end-to-end test at its first checkpoint, minutes in, with twenty copies of the error."""
    from depthbins.files import free_bytes

    if hasattr(config, "workerinput"):  # xdist workers: the controller has checked
        return
    base = Path(config.option.basetemp or tempfile.gettempdir())
    needed, free = float(os.environ.get("DEPTHBINS_TESTS_DISK_GB", DISK_NEEDED_GB)), free_bytes(base)
    if free is not None and free / 1e9 < needed:
        raise pytest.UsageError(
            f"the suite writes up to {needed:g} GB of checkpoints under {base}, and {free / 1e9:.1f} GB is free there: "
            "free some space, or point --basetemp at a larger disk (DEPTHBINS_TESTS_DISK_GB=0 skips this check)"
        )


def pytest_collection_modifyitems(session, config, items):
    rank = {path: i for i, path in enumerate(RUN_FIRST)}
    items.sort(key=lambda item: rank.get(item.nodeid.split("::")[0], len(RUN_FIRST)))  # stable: the rest in collection order


#: The tiny synthetic tree: 3 drives over 3 dates (different image sizes), 8 frames, ~1/5 of KITTI's size.
TINY = dict(drives=3, frames=8, test_drives=2, seed=0, image_scale=0.2, ext="jpg", azimuth_step=1.0, val_fraction=0.2, test_stride=3, workers=1)


@pytest.fixture(autouse=True)
def _seed():
    torch.manual_seed(0)
    np.random.seed(0)
    yield


@pytest.fixture(scope="session")
def kitti_tree(tmp_path_factory):
    """Read-only synthetic KITTI-layout tree: ``(root, split_dir)``. Copy it before modifying."""
    from depthbins.data.synthetic.generator import SynthConfig, generate_dataset

    root = tmp_path_factory.mktemp("kitti") / "raw"
    split_dir = generate_dataset(SynthConfig(root=str(root), **TINY), progress=False)
    return root, split_dir


@pytest.fixture(scope="module")
def module_dir(request, tmp_path_factory):
    """A folder for the runs a module's tests share, deleted when the module ends unless one of its
    tests failed (then kept for reading, as pytest keeps a failed test's ``tmp_path``). Each training
    writes a ~0.3 GB ``last.ckpt`` (two ResNet-18s with Adam's moments); kept to the session's end, the
    modules' runs filled a CI disk."""
    path = tmp_path_factory.mktemp(request.module.__name__.rpartition(".")[2])
    failed = request.session.testsfailed
    yield path
    if request.session.testsfailed == failed:
        shutil.rmtree(path, ignore_errors=True)


@pytest.fixture
def kitti_copy(kitti_tree, tmp_path):
    """A private, writable copy of the tree."""
    root, split_dir = kitti_tree
    dst = tmp_path / "raw"
    shutil.copytree(root, dst)
    return dst, dst / split_dir.relative_to(root)
