"""depthbins-report on a generated sweep directory with one failed job."""

from __future__ import annotations

import json

import pytest
import yaml

from depthbins.cli.report import main
from depthbins.report import collect, render


def _job(root, n, overrides, metrics=None, status="completed", error=None):
    d = root / str(n)
    (d / ".hydra").mkdir(parents=True)
    (d / ".hydra" / "overrides.yaml").write_text(yaml.safe_dump(overrides))
    (d / "status.json").write_text(json.dumps({"status": status, **({"error": error} if error else {})}))
    if metrics:
        (d / "metrics.json").write_text(json.dumps({"metrics": {f"test/{k}": v for k, v in metrics.items()}}))


M = dict(abs_rel=0.13, sq_rel=0.96, rmse=5.1, rmse_log=0.205, a1=0.846, a2=0.951, a3=0.979)


@pytest.fixture
def sweep(tmp_path):
    _job(tmp_path, 0, ["discretization=ud", "bins=32", "data=kitti"], {**M, "abs_rel": 0.125})
    _job(tmp_path, 1, ["discretization=sid", "bins=32", "data=kitti"], {**M, "rmse": 4.9, "a1": 0.9})
    _job(tmp_path, 2, ["discretization=addv", "bins=32", "data=kitti"], None, "failed", "ConfigError: temperature=2")
    return tmp_path


def test_report_table_bold_and_failed_jobs(sweep, capsys):
    jobs = collect(sweep)
    md = render(jobs, "markdown")
    assert "| discretization=ud | **0.125** |" in md
    assert "| discretization=sid | 0.130 |" in md and "**4.900**" in md and "**0.900**" in md
    assert "- 2 (discretization=addv): failed: ConfigError: temperature=2" in md
    tex = render(jobs, "latex")
    assert "\\textbf{0.125}" in tex and "\\toprule" in tex and "% not in the table: 2" in tex
    main([str(sweep)])
    assert (sweep / "report.md").is_file() and (sweep / "report.tex").is_file()
    rows = (sweep / "report.csv").read_text().splitlines()
    assert rows[0].startswith("job,label,status,abs_rel") and rows[3].startswith("2,discretization=addv,failed,")
    assert "wrote" in capsys.readouterr().out


def test_table2_layout_for_t2_experiments(tmp_path):
    _job(tmp_path, 0, ["experiment=t2_addv16"], M)
    _job(tmp_path, 1, ["experiment=t2_addv32"], {**M, "abs_rel": 0.119})
    md = render(collect(tmp_path), "markdown")
    assert md.splitlines()[0] == "| run | Abs Rel | RMSE | δ<1.25 |"
    assert "| experiment=t2_addv32 | **0.119** |" in md


def test_report_of_a_folder_without_jobs(tmp_path):
    with pytest.raises(SystemExit, match="no job directories"):
        main([str(tmp_path)])
