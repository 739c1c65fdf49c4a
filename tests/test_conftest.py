"""The suite's own guard: it refuses to start on a disk that cannot hold its runs."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _collect(tmp_path, needed_gb: str) -> subprocess.CompletedProcess:
    env = {**os.environ, "DEPTHBINS_TESTS_DISK_GB": needed_gb}
    cmd = [sys.executable, "-m", "pytest", "-p", "no:xdist", "--collect-only", "-q", f"--basetemp={tmp_path / 'base'}", "tests/test_geometry.py"]
    return subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True, timeout=120)


def test_the_suite_refuses_to_start_without_room_for_its_checkpoints_and_names_the_folder(tmp_path):
    out = _collect(tmp_path, "1e9")  # a billion GB: no disk has it
    assert out.returncode == 4, out.stdout + out.stderr
    assert f"GB of checkpoints under {tmp_path}" in out.stderr and "GB is free there" in out.stderr
    assert "DEPTHBINS_TESTS_DISK_GB=0" in out.stderr


def test_the_disk_check_can_be_switched_off(tmp_path):
    out = _collect(tmp_path, "0")
    assert out.returncode == 0, out.stdout + out.stderr
    assert "test_geometry.py" in out.stdout
