"""Collecting a multirun sweep into the layout of the paper's Table 1 / Table 2.

Every job directory (``<sweep>/<n>/`` with ``.hydra/overrides.yaml``) becomes a row labelled by the
overrides that distinguish it from the other jobs. Best values per column are bold (lowest error,
highest accuracy). Jobs that failed or produced no metrics are listed under the table, never hidden.
"""

from __future__ import annotations

import csv
import io
import json
from dataclasses import dataclass, field
from pathlib import Path

import yaml

ERRORS = ("abs_rel", "sq_rel", "rmse", "rmse_log")
ACCURACIES = ("a1", "a2", "a3")
HEADERS = {"abs_rel": "Abs Rel", "sq_rel": "Sq Rel", "rmse": "RMSE", "rmse_log": "RMSE log", "a1": "δ<1.25", "a2": "δ<1.25²", "a3": "δ<1.25³"}
LATEX = {"a1": r"$\delta<1.25$", "a2": r"$\delta<1.25^2$", "a3": r"$\delta<1.25^3$"}
TABLE1 = ERRORS + ACCURACIES
TABLE2 = ("abs_rel", "rmse", "a1")


@dataclass
class Job:
    path: Path
    overrides: dict[str, str]
    status: str
    metrics: dict[str, float] = field(default_factory=dict)
    error: str | None = None


def collect(sweep_dir: str | Path) -> list[Job]:
    sweep_dir = Path(sweep_dir)
    jobs = []
    for d in sorted((p for p in sweep_dir.iterdir() if (p / ".hydra" / "overrides.yaml").is_file()), key=lambda p: (len(p.name), p.name)):
        overrides = dict(o.split("=", 1) for o in yaml.safe_load((d / ".hydra" / "overrides.yaml").read_text()) or [] if "=" in o)
        status = json.loads((d / "status.json").read_text()) if (d / "status.json").is_file() else {"status": "unknown"}
        metrics = {}
        if (d / "metrics.json").is_file():
            metrics = {k[5:]: v for k, v in json.loads((d / "metrics.json").read_text())["metrics"].items() if k.startswith("test/")}
        state = status.get("status", "unknown")
        if state == "completed" and not metrics:
            state = "no metrics"
        jobs.append(Job(d, overrides, state, metrics, status.get("error")))
    if not jobs:
        raise FileNotFoundError(f"{sweep_dir}: no job directories (with .hydra/overrides.yaml) found")
    return jobs


def distinguishing_keys(jobs: list[Job]) -> list[str]:
    keys = sorted({k for j in jobs for k in j.overrides})
    return [k for k in keys if len({j.overrides.get(k) for j in jobs}) > 1] or keys[:1]


def _label(job: Job, keys: list[str]) -> str:
    return ", ".join(f"{k}={job.overrides[k]}" for k in keys if k in job.overrides) or job.path.name


def layout_for(jobs: list[Job]) -> tuple[str, ...]:
    experiments = [j.overrides.get("experiment", "") for j in jobs]
    return TABLE2 if experiments and all(e.startswith("t2_") for e in experiments) else TABLE1


def best(rows: list[Job], column: str) -> float | None:
    values = [j.metrics[column] for j in rows if column in j.metrics]
    if not values:
        return None
    return min(values) if column in ERRORS else max(values)


def render(jobs: list[Job], fmt: str = "markdown", columns: tuple[str, ...] | None = None) -> str:
    columns = columns or layout_for(jobs)
    done = [j for j in jobs if j.metrics]
    missing = [j for j in jobs if not j.metrics]
    keys = distinguishing_keys(jobs)
    bests = {c: best(done, c) for c in columns}

    def cell(job, c, bold):
        if c not in job.metrics:
            return "–"
        text = f"{job.metrics[c]:.3f}"
        return bold(text) if bests[c] is not None and abs(job.metrics[c] - bests[c]) < 5e-4 else text

    out = io.StringIO()
    if fmt == "markdown":
        out.write("| run | " + " | ".join(HEADERS[c] for c in columns) + " |\n")
        out.write("|---|" + "---:|" * len(columns) + "\n")
        for j in done:
            out.write(f"| {_label(j, keys)} | " + " | ".join(cell(j, c, lambda t: f"**{t}**") for c in columns) + " |\n")
        if missing:
            out.write("\nNot in the table:\n")
            for j in missing:
                out.write(f"- {j.path.name} ({_label(j, keys)}): {j.status}{': ' + j.error if j.error else ''}\n")
    elif fmt == "latex":
        out.write("\\begin{tabular}{l" + "c" * len(columns) + "}\n\\toprule\n")
        out.write("run & " + " & ".join(LATEX.get(c, HEADERS[c]) for c in columns) + " \\\\\n\\midrule\n")
        for j in done:
            label = _label(j, keys).replace("_", "\\_")
            out.write(label + " & " + " & ".join(cell(j, c, lambda t: f"\\textbf{{{t}}}") for c in columns) + " \\\\\n")
        out.write("\\bottomrule\n\\end{tabular}\n")
        for j in missing:
            out.write(f"% not in the table: {j.path.name} ({_label(j, keys)}): {j.status}\n")
    elif fmt == "csv":
        writer = csv.writer(out)
        writer.writerow(["job", "label", "status"] + list(TABLE1))
        for j in jobs:
            writer.writerow([j.path.name, _label(j, keys), j.status] + [f"{j.metrics[c]:.6f}" if c in j.metrics else "" for c in TABLE1])
    else:
        raise ValueError(f"format must be markdown, latex or csv, got {fmt!r}")
    return out.getvalue()


def write_report(sweep_dir: str | Path, out_dir: str | Path | None = None) -> dict[str, Path]:
    jobs = collect(sweep_dir)
    out_dir = Path(out_dir or sweep_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = {}
    for fmt, ext in (("markdown", "md"), ("latex", "tex"), ("csv", "csv")):
        paths[fmt] = out_dir / f"report.{ext}"
        paths[fmt].write_text(render(jobs, fmt))
    return paths
