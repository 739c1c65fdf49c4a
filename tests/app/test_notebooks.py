"""The notebooks execute end to end against a tiny checkpoint and a small sweep directory."""

from __future__ import annotations

from pathlib import Path

import nbformat
import pytest
from nbclient import NotebookClient

from tests.app.helpers import data_args, train
from tests.test_report import M, _job

pytestmark = pytest.mark.slow
NOTEBOOKS = sorted((Path(__file__).resolve().parents[2] / "notebooks").glob("*.ipynb"))


@pytest.fixture(scope="module")
def artifacts(kitti_tree, module_dir):
    base = module_dir
    run_dir = base / "run"
    out = train(*data_args(kitti_tree), "debug=fast", "bins=8", "test=false", f"hydra.run.dir={run_dir}")
    assert out.returncode == 0, out.stderr[-2000:]
    sweep = base / "sweep"
    _job(sweep, 0, ["discretization=ud"], M)
    _job(sweep, 1, ["discretization=addv"], None, "failed", "boom")
    return run_dir / "checkpoints" / "last.ckpt", sweep


def test_there_are_three_notebooks():
    assert [p.stem for p in NOTEBOOKS] == ["bins", "qualitative", "results", "uncertainty"]


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.stem)
def test_notebook_runs(path, artifacts, monkeypatch):
    ckpt, sweep = artifacts
    monkeypatch.setenv("DEPTHBINS_CKPT", str(ckpt))
    monkeypatch.setenv("DEPTHBINS_SWEEP", str(sweep))
    monkeypatch.delenv("MPLBACKEND", raising=False)  # Jupyter's inline backend, as a user gets it
    nb = nbformat.read(path, as_version=4)
    NotebookClient(nb, timeout=300, kernel_name="python3", resources={"metadata": {"path": str(path.parent)}}).execute()
    outputs = [o for c in nb.cells if c.cell_type == "code" for o in c.get("outputs", [])]
    assert not [o for o in outputs if o.get("output_type") == "error"]
    figure_cells = [c for c in nb.cells if c.cell_type == "code" and "plt.subplots" in c.source]
    assert figure_cells
    for cell in figure_cells:  # every figure is displayed inline, as a PNG
        assert any("image/png" in o.get("data", {}) for o in cell.get("outputs", [])), cell.source[:80]
    if path.stem == "bins":  # Fig. 5b: the median-scaled prediction lies on the axis with the ground truth
        text = "".join(o.get("text", "") for o in outputs)
        shares = [float(v) for v in text.split("inside the axis: [")[1].split("]")[0].split(",")]
        assert shares and all(s > 0.9 for s in shares)
    if path.stem == "uncertainty":  # the table and a decile curve per source, the volume's and post
        text = "".join(o.get("text", "") for o in outputs)
        assert "AUSE Abs Rel" in text and "entropy |" in text and "post |" in text
        deciles = text.split("mean AbsRel per decile: ")[1]
        assert "'entropy': [" in deciles and "'post': [" in deciles
        assert "Calibration in metres" in text and "depth_std |" in text.split("Calibration in metres")[1]  # d) the volume's intervals
        reliability = next(c for c in nb.cells if c.cell_type == "code" and "plot_reliability" in c.source)
        assert any("image/png" in o.get("data", {}) for o in reliability.get("outputs", []))
    if path.stem == "results":
        text = "".join(str(o.get("data", {}).get("text/markdown", "")) + o.get("text", "") for o in outputs)
        assert "discretization=ud" in text and "failed" in text and "mean AbsRel" in text
