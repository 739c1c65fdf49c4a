"""Collecting a sweep: every job directory (and, for a basic sweep, every job its ``multirun.yaml``
names that never started) with its overrides, state (completed, failed, killed, stale, empty, unreadable
metrics, …) and test
metrics; what a table cannot show is kept in :attr:`Job.notes`."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import yaml

from depthbins.app.results import read_json


@dataclass
class Job:
    path: Path
    overrides: dict[str, str]
    status: str
    metrics: dict[str, float] = field(default_factory=dict)
    error: str | None = None
    notes: list[str] = field(default_factory=list)  # what the table cannot show: non-finite metrics left out, an unreadable status
    requeues: list = field(default_factory=list)  # the steps at which the scheduler's time limit / pre-emption requeued it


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


def _is_job_dir(path: Path) -> bool:
    """A job's folder: it holds the job's config, or it is named by a job number (``0``, ``1``, …)."""
    return path.is_dir() and ((path / ".hydra" / "overrides.yaml").is_file() or path.name.isdigit())


def collect(sweep_dir: str | Path) -> list[Job]:
    """Every job of a sweep: the directories on disk and, for a basic sweep, the jobs its
    ``multirun.yaml`` names that never started."""
    sweep_dir = Path(sweep_dir)
    planned = planned_jobs(sweep_dir)
    jobs = []
    for d in sorted((p for p in sweep_dir.iterdir() if _is_job_dir(p)), key=lambda p: (len(p.name), p.name)):
        if not (d / ".hydra" / "overrides.yaml").is_file():  # a job folder the job never wrote its config into
            overrides = planned[int(d.name)] if planned and d.name.isdigit() and int(d.name) < len(planned) else {}
            jobs.append(Job(d, overrides, "empty", {}, f"{d} holds no .hydra/overrides.yaml: the job never got as far as its config "
                                                       "(killed at its start, or still starting)"))
            continue
        try:
            overrides = dict(o.split("=", 1) for o in yaml.safe_load((d / ".hydra" / "overrides.yaml").read_text()) or [] if "=" in o)
        except yaml.YAMLError:
            overrides = {}
        state, detail = job_state(d)
        data, why = read_json(d / "metrics.json")
        found = {k[5:]: v for k, v in (data or {}).get("metrics", {}).items() if k.startswith("test/")}
        metrics = {k: float(v) for k, v in found.items() if isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)}
        notes = []
        if len(metrics) < len(found):
            notes.append("left out of the table, not finite: " + ", ".join(f"{k}={found[k]}" for k in found if k not in metrics))
        if state == "unreadable":
            notes.append(str(detail))  # "unreadable status.json (…)"
        if data is None and why != "missing":
            notes.append(f"{d / 'metrics.json'}: {why}")
            if state == "completed":
                state, detail = "unreadable metrics", notes[-1]
        if state == "completed" and not metrics:
            state = "no metrics" if not found else "non-finite metrics"
            detail = notes[0] if found else detail
        record, _ = read_json(d / "status.json")
        requeues = [r.get("step") for r in (record or {}).get("requeues") or [] if isinstance(r, dict)]
        jobs.append(Job(d, overrides, state, metrics, detail, notes, requeues))
    if planned:
        present = {j.path.name for j in jobs}
        for n, overrides in enumerate(planned):
            if str(n) not in present:
                jobs.append(Job(sweep_dir / str(n), overrides, "never started", {}, "named in multirun.yaml; no job directory"))
        jobs.sort(key=lambda j: (len(j.path.name), j.path.name))
    if not jobs:
        raise FileNotFoundError(f"{sweep_dir}: no job directories (with .hydra/overrides.yaml) found")
    return jobs


def collect_many(sweep_dirs) -> list[Job]:
    """:func:`collect` over several sweeps (e.g. the same rows run with more seeds later, or one
    sweep per core): their jobs form one table."""
    dirs = [sweep_dirs] if isinstance(sweep_dirs, (str, Path)) else list(sweep_dirs)
    return [job for d in dirs for job in collect(d)]


def distinguishing_keys(jobs: list[Job], ignore: tuple[str, ...] = ()) -> list[str]:
    keys = sorted({k for j in jobs for k in j.overrides if k not in ignore})
    return [k for k in keys if len({j.overrides.get(k) for j in jobs}) > 1] or keys[:1]
