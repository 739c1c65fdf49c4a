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

from depthbins.app.results import read_json
from depthbins.files import atomic_write_text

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


#: A job whose status says "running" but whose heartbeat is older than this is reported as stale.
STALE_AFTER_S = 600.0


def process_alive(status: dict) -> bool | None:
    """Whether the job's process still runs: ``None`` when it ran on another host (cannot tell)."""
    import os
    import socket

    pid, host = status.get("pid"), status.get("host")
    if not isinstance(pid, int) or host != socket.gethostname():
        return None
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def job_state(job_dir: Path) -> tuple[str, str | None]:
    """``(state, detail)`` of a job from its ``status.json``: completed, failed, interrupted,
    running, killed (its process is gone), stale (no heartbeat), unknown, or why the file is unreadable."""
    import time

    status, why = read_json(job_dir / "status.json")
    if status is None:
        return ("unknown", "no status.json") if why == "missing" else ("unreadable", why)
    state = str(status.get("status", "unknown"))
    if state != "running":
        return state, status.get("error")
    alive = process_alive(status)
    step = f" at step {status['global_step']}" if "global_step" in status else ""
    if alive is False:
        return "killed", f"its process {status.get('pid')} is gone{step}; continue it with resume={job_dir}"
    age = time.time() - float(status.get("heartbeat", status.get("started", time.time())))
    if alive is None and age > STALE_AFTER_S:
        return "stale", f"no heartbeat for {age / 3600:.1f} h from {status.get('host', '?')}{step} (killed?)"
    return "running", f"on {status.get('host', '?')}{step}"


def planned_jobs(sweep_dir: Path) -> list[dict[str, str]] | None:
    """The override lists of every job a basic-sweeper ``multirun.yaml`` names, in job order
    (``None`` for other sweepers, e.g. Optuna, whose jobs are not known in advance)."""
    from hydra._internal.core_plugins.basic_sweeper import BasicSweeper
    from hydra.core.override_parser.overrides_parser import OverridesParser
    from omegaconf import OmegaConf

    path = sweep_dir / "multirun.yaml"
    if not path.is_file():
        return None
    try:
        cfg = OmegaConf.load(path)
        target = str(OmegaConf.select(cfg, "hydra.sweeper._target_", default=""))
        if not target.endswith("BasicSweeper"):
            return None
        params = OmegaConf.select(cfg, "hydra.sweeper.params", default=None) or {}
        arguments = [f"{k}={v}" for k, v in params.items()] + list(OmegaConf.select(cfg, "hydra.overrides.task", default=[]) or [])
        batches = BasicSweeper.split_arguments(OverridesParser.create().parse_overrides(arguments), None)
    except Exception:  # an unreadable or unusual multirun.yaml: list what is on disk only
        return None
    return [dict(o.split("=", 1) for o in job if "=" in o) for batch in batches for job in batch]


def collect(sweep_dir: str | Path) -> list[Job]:
    """Every job of a sweep: the directories on disk and, for a basic sweep, the jobs its
    ``multirun.yaml`` names that never started."""
    sweep_dir = Path(sweep_dir)
    jobs = []
    for d in sorted((p for p in sweep_dir.iterdir() if (p / ".hydra" / "overrides.yaml").is_file()), key=lambda p: (len(p.name), p.name)):
        try:
            overrides = dict(o.split("=", 1) for o in yaml.safe_load((d / ".hydra" / "overrides.yaml").read_text()) or [] if "=" in o)
        except yaml.YAMLError:
            overrides = {}
        state, detail = job_state(d)
        data, _ = read_json(d / "metrics.json")
        metrics = {k[5:]: v for k, v in (data or {}).get("metrics", {}).items() if k.startswith("test/")}
        if state == "completed" and not metrics:
            state = "no metrics"
        jobs.append(Job(d, overrides, state, metrics, detail))
    planned = planned_jobs(sweep_dir)
    if planned:
        present = {j.path.name for j in jobs}
        for n, overrides in enumerate(planned):
            if str(n) not in present:
                jobs.append(Job(sweep_dir / str(n), overrides, "never started", {}, "named in multirun.yaml; no job directory"))
        jobs.sort(key=lambda j: (len(j.path.name), j.path.name))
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
        atomic_write_text(paths[fmt], render(jobs, fmt))
    return paths
