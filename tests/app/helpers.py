"""Running the real entry points in subprocesses on the session's tiny synthetic tree."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

BIN = Path(sys.executable).parent


def env() -> dict:
    return dict(os.environ, WANDB_MODE="offline", WANDB_SILENT="true", HYDRA_FULL_ERROR="1", OMP_NUM_THREADS="1", PYTHONUNBUFFERED="1")


def data_args(kitti_tree) -> list[str]:
    root, split_dir = kitti_tree
    return ["data=kitti", f"data.root={root}", f"data.split_dir={split_dir}"]


def train(*overrides: str, timeout: int = 600, multirun: bool = False) -> subprocess.CompletedProcess:
    from tests.app import warm

    cmd = [str(BIN / "depthbins-train")] + (["-m"] if multirun else []) + list(overrides)
    return warm.run(cmd, env=env(), timeout=timeout)


def status(run_dir: Path) -> dict:
    return json.loads((Path(run_dir) / "status.json").read_text())
