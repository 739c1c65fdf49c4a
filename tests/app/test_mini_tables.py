"""The mini reproduction's command (``python -m studies.mini_tables``) in miniature: 2 rows x 2 seeds, 2 steps."""

from __future__ import annotations

import csv
import subprocess
import sys
from pathlib import Path

import pytest

from tests.app.helpers import data_args, env

ROOT = Path(__file__).resolve().parents[2]

pytestmark = pytest.mark.slow


def test_mini_tables_sweeps_rows_over_seeds_and_writes_the_report(kitti_tree, tmp_path):
    sweep, results = tmp_path / "sweep", tmp_path / "results.md"
    cmd = [sys.executable, "-m", "studies.mini_tables", "--rows", "mini_t1_monodepth2,mini_t1_addv32", "--seeds", "0,1", "--parallel", "2",
           "--sweep-dir", str(sweep), "--out", str(results), *data_args(kitti_tree), "debug=fast", "trainer.max_steps=2", "+trainer.limit_train_batches=2"]
    out = subprocess.run(cmd, capture_output=True, text=True, env=env(), timeout=900, cwd=ROOT)
    assert out.returncode == 0, (out.stdout + out.stderr)[-3000:]
    # two sweeps side by side, one row each, both seeds in each; one report over both
    parts = sorted(p.name for p in sweep.iterdir() if p.is_dir())
    assert parts == ["part0", "part1"]
    assert sum(1 for part in parts for p in (sweep / part).iterdir() if p.is_dir() and p.name.isdigit()) == 4
    text = results.read_text()
    assert "python -m studies.mini_tables --rows mini_t1_monodepth2,mini_t1_addv32 --seeds 0,1 --parallel 2" in text
    assert "--baseline experiment=mini_t1_monodepth2" in text
    # one line per row, two seeds each, the baseline marked and the other row compared with it
    depth_table = text.split("Uncertainty (sparsification")[0]  # the uncertainty table below has a line per row and source
    lines = [line for line in depth_table.splitlines() if line.startswith("| experiment=")]
    assert len(lines) == 2, text
    assert all("±" in line for line in lines)
    rows = list(csv.DictReader((sweep / "report.csv").open()))
    assert {r["seeds"] for r in rows} == {"2"}, rows
    assert {r["label"]: r["baseline"] for r in rows} == {"experiment=mini_t1_monodepth2": "1", "experiment=mini_t1_addv32": "0"}
    other = next(r for r in rows if r["baseline"] == "0")
    assert float(other["d_abs_rel_lo"]) <= float(other["d_abs_rel"]) <= float(other["d_abs_rel_hi"])


def test_mini_tables_refuses_a_single_seed(tmp_path):
    out = subprocess.run([sys.executable, "-m", "studies.mini_tables", "--rows", "mini_t1_addv32", "--seeds", "0", "--out", ""],
                         capture_output=True, text=True, env=env(), timeout=60, cwd=ROOT)
    assert out.returncode == 1 and "at least two seeds" in out.stderr
