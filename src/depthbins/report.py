"""Collecting a multirun sweep into the layout of the paper's Table 1 / Table 2.

Every job directory (``<sweep>/<n>/`` with ``.hydra/overrides.yaml``) becomes a row labelled by the
overrides that distinguish it from the other jobs. Best values per column are bold (lowest error,
highest accuracy). Jobs that failed or produced no metrics are listed under the table, never hidden.

**Multi-seed studies.** Jobs that differ only in ``seed`` form one row: each metric as mean ± std
over the seeds (sample std), with the number of seeds. With ``baseline=<k=v,…>`` (the row whose
overrides include those), every other row gets a **paired** comparison of AbsRel with it: the
per-image differences ``AbsRel_row(s, i) − AbsRel_baseline(s, i)`` over the seeds ``s`` both rows
ran and the test images ``i`` (``per_image.csv`` of each job), their mean, and a two-way bootstrap
95 % interval that resamples seeds and images (:func:`paired_difference`). Only a difference
whose interval excludes 0 is marked (✓); with one seed the interval covers the images only, and the
table says so.
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
from dataclasses import dataclass, field
from pathlib import Path

import yaml

from depthbins.app.results import read_json
from depthbins.files import atomic_write_text
from depthbins.metrics.depth_errors import METRIC_NAMES

ERRORS = METRIC_NAMES[:4]  # lower is better
ACCURACIES = METRIC_NAMES[4:]  # higher is better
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
    notes: list[str] = field(default_factory=list)  # what the table cannot show: non-finite metrics left out, an unreadable status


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
        found = {k[5:]: v for k, v in (data or {}).get("metrics", {}).items() if k.startswith("test/")}
        metrics = {k: float(v) for k, v in found.items() if isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)}
        notes = []
        if len(metrics) < len(found):
            notes.append("left out of the table, not finite: " + ", ".join(f"{k}={found[k]}" for k in found if k not in metrics))
        if state == "unreadable":
            notes.append(str(detail))  # "unreadable status.json (…)"
        if state == "completed" and not metrics:
            state = "no metrics" if not found else "non-finite metrics"
            detail = notes[0] if found else detail
        jobs.append(Job(d, overrides, state, metrics, detail, notes))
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


def collect_many(sweep_dirs) -> list[Job]:
    """:func:`collect` over several sweeps (e.g. the same rows run with more seeds later, or one
    sweep per core): their jobs form one table."""
    dirs = [sweep_dirs] if isinstance(sweep_dirs, (str, Path)) else list(sweep_dirs)
    return [job for d in dirs for job in collect(d)]


def distinguishing_keys(jobs: list[Job], ignore: tuple[str, ...] = ()) -> list[str]:
    keys = sorted({k for j in jobs for k in j.overrides if k not in ignore})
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
        out.write(_warnings(jobs))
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


def _warnings(jobs: list[Job], prefix: str = "- ") -> str:
    """A line per job in the table with something the table cannot show (:attr:`Job.notes`)."""
    lines = [f"{prefix}{j.path.name} ({', '.join(f'{k}={v}' for k, v in j.overrides.items())}): {'; '.join(j.notes)}" for j in jobs if j.metrics and j.notes]
    return ("\nWarnings:\n" + "\n".join(lines) + "\n") if lines else ""


# ---------------------------------------------------------------------------- multi-seed rows
SEED_KEY = "seed"


@dataclass
class Comparison:
    """A row's paired AbsRel difference to the baseline row (row − baseline)."""

    mean: float
    lo: float
    hi: float
    seeds: int
    images: int

    @property
    def significant(self) -> bool:
        return self.lo > 0 or self.hi < 0


@dataclass
class Row:
    """Jobs that differ only in their seed."""

    label: str
    overrides: dict[str, str]
    jobs: list[Job]
    mean: dict[str, float] = field(default_factory=dict)
    std: dict[str, float] = field(default_factory=dict)
    versus: Comparison | None = None
    is_baseline: bool = False

    @property
    def n(self) -> int:
        return len(self.jobs)


def group_by_seed(jobs: list[Job]) -> list[Row]:
    """Completed jobs grouped by their overrides without ``seed``, in job order."""
    import numpy as np

    done = [j for j in jobs if j.metrics]
    keys = distinguishing_keys(done or jobs, ignore=(SEED_KEY,))
    groups: dict[tuple, Row] = {}
    for j in done:
        rest = {k: v for k, v in j.overrides.items() if k != SEED_KEY}
        key = tuple(sorted(rest.items()))
        if key not in groups:
            groups[key] = Row(", ".join(f"{k}={rest[k]}" for k in keys if k in rest) or j.path.name, rest, [])
        groups[key].jobs.append(j)
    for row in groups.values():
        for c in (*TABLE1, *uncertainty_columns(row.jobs)):
            values = [j.metrics[c] for j in row.jobs if c in j.metrics]
            if values:
                row.mean[c] = float(np.mean(values))
                row.std[c] = float(np.std(values, ddof=1)) if len(values) > 1 else 0.0
    return list(groups.values())


def uncertainty_columns(jobs: list[Job]) -> list[str]:
    """The ``ause_<metric>/<source>`` / ``aurg_…`` keys any of ``jobs`` recorded, in table order."""
    from depthbins.app.results import uncertainty_keys

    sources = sorted({k.split("/", 1)[1] for j in jobs for k in j.metrics if k.startswith(("ause_", "aurg_"))}, key=_source_order)
    present = {k for j in jobs for k in j.metrics}
    return [k for k in uncertainty_keys(sources) if k in present]


def _source_order(name: str) -> tuple[int, str]:
    from depthbins.discretization.uncertainty import SOURCES

    names = list(SOURCES)
    return (names.index(name) if name in names else len(names), name)


def _per_image(job: Job, metric: str = "abs_rel") -> dict[int, float] | None:
    """``{image index: value}`` of one column of the job's ``per_image.csv`` (an Eigen metric or
    an uncertainty score such as ``ause_abs_rel/entropy``)."""
    from depthbins.app.results import read_per_image

    values = read_per_image(job.path, column=metric)
    return None if values is None else {i: v for i, v in values.items() if math.isfinite(v)}


def paired_difference(row: Row, base: Row, metric: str = "abs_rel", n_boot: int = 4000, seed: int = 0, base_metric: str | None = None) -> Comparison | None:
    """Mean per-image difference ``row − base`` over the seeds both ran and the images both saw,
    with a two-way bootstrap 95 % interval (seeds and images resampled with replacement, each
    replicate the mean of the resampled seed × image grid). ``base_metric``: the baseline's column
    when it differs (a discrete head's ``ause_abs_rel/entropy`` against the continuous head's
    ``ause_abs_rel/post``). ``None`` without per-image results."""
    import numpy as np

    by_seed = lambda r: {j.overrides.get(SEED_KEY, "?"): j for j in r.jobs}  # noqa: E731
    mine, theirs = by_seed(row), by_seed(base)
    pairs = []
    for s in sorted(set(mine) & set(theirs)):
        a, b = _per_image(mine[s], metric), _per_image(theirs[s], base_metric or metric)
        if a and b:
            pairs.append((a, b))
    if not pairs:
        return None
    images = sorted(set.intersection(*(set(a) & set(b) for a, b in pairs)))
    if not images:
        return None
    D = np.array([[a[i] - b[i] for i in images] for a, b in pairs])  # (seeds, images)
    rng = np.random.default_rng(seed)
    S, I = D.shape
    reps = np.empty(n_boot)
    for k in range(n_boot):
        si = rng.integers(0, S, S)
        ii = rng.integers(0, I, I)
        reps[k] = D[np.ix_(si, ii)].mean()
    lo, hi = np.percentile(reps, [2.5, 97.5])
    return Comparison(float(D.mean()), float(lo), float(hi), S, I)


def _matches(row: Row, spec: str) -> bool:
    wanted = dict(item.split("=", 1) for item in spec.split(",") if "=" in item)
    return bool(wanted) and all(row.overrides.get(k) == v for k, v in wanted.items())


def seed_rows(jobs: list[Job], baseline: str | None = None) -> list[Row]:
    """:func:`group_by_seed` with the paired comparison to ``baseline`` (``k=v[,k2=v2]``)."""
    rows = group_by_seed(jobs)
    if baseline:
        matches = [r for r in rows if _matches(r, baseline)]
        if len(matches) != 1:
            found = "no row" if not matches else f"{len(matches)} rows"
            raise ValueError(f"baseline={baseline!r} matches {found}; rows: " + "; ".join(r.label for r in rows))
        base = matches[0]
        base.is_baseline = True
        for r in rows:
            if r is not base:
                r.versus = paired_difference(r, base)
    return rows


def render_seeds(jobs: list[Job], fmt: str = "markdown", columns: tuple[str, ...] | None = None, baseline: str | None = None) -> str:
    """The multi-seed table: mean ± std per metric, seeds, and the paired AbsRel comparison."""
    columns = columns or layout_for(jobs)
    rows = seed_rows(jobs, baseline)
    missing = [j for j in jobs if not j.metrics]
    bests = {}
    for c in columns:
        values = [r.mean[c] for r in rows if c in r.mean]
        bests[c] = (min(values) if c in ERRORS else max(values)) if values else None
    base_label = next((r.label for r in rows if r.is_baseline), None)

    def cell(r, c, bold):
        if c not in r.mean:
            return "–"
        text = f"{r.mean[c]:.3f} ± {r.std[c]:.3f}" if r.n > 1 else f"{r.mean[c]:.3f}"
        return bold(text) if bests[c] is not None and abs(r.mean[c] - bests[c]) < 5e-4 else text

    def versus(r, minus="−"):
        if r.is_baseline:
            return "baseline"
        v = r.versus
        if v is None:
            return "–"
        fmt_ = lambda x: f"{x:+.3f}".replace("-", minus)  # noqa: E731
        return f"{fmt_(v.mean)} [{fmt_(v.lo)}, {fmt_(v.hi)}]" + (" ✓" if v.significant else "")

    out = io.StringIO()
    one_seed = any(r.versus is not None and r.versus.seeds == 1 for r in rows)
    if fmt == "markdown":
        head = ["run", "seeds"] + [HEADERS[c] for c in columns] + ([f"Δ AbsRel vs {base_label} (95 % CI)"] if base_label else [])
        out.write("| " + " | ".join(head) + " |\n|---|---:|" + "---:|" * (len(head) - 2) + "\n")
        for r in rows:
            cells = [r.label, str(r.n)] + [cell(r, c, lambda t: f"**{t}**") for c in columns] + ([versus(r)] if base_label else [])
            out.write("| " + " | ".join(cells) + " |\n")
        if base_label:
            out.write("\nΔ: mean per-image AbsRel difference to the baseline, paired over seeds and test images; "
                      "95 % interval from a two-way bootstrap over seeds and images; ✓: the interval excludes 0.\n")
            if one_seed:
                out.write("(Rows with one common seed: the interval covers image variation only, not seed variation.)\n")
        out.write(_warnings(jobs))
        if missing:
            out.write("\nNot in the table:\n")
            for j in missing:
                label = ", ".join(f"{k}={v}" for k, v in j.overrides.items())
                out.write(f"- {j.path.name} ({label}): {j.status}{': ' + j.error if j.error else ''}\n")
    elif fmt == "latex":
        out.write("\\begin{tabular}{lr" + "c" * len(columns) + ("c" if base_label else "") + "}\n\\toprule\n")
        head = ["run", "seeds"] + [LATEX.get(c, HEADERS[c]) for c in columns] + ([r"$\Delta$ AbsRel (95\,\% CI)"] if base_label else [])
        out.write(" & ".join(head) + " \\\\\n\\midrule\n")
        for r in rows:
            cells = [r.label.replace("_", "\\_"), str(r.n)] + [cell(r, c, lambda t: f"\\textbf{{{t}}}").replace("±", "$\\pm$") for c in columns]
            if base_label:
                cells.append(versus(r, "-").replace("✓", "$\\checkmark$"))
            out.write(" & ".join(cells) + " \\\\\n")
        out.write("\\bottomrule\n\\end{tabular}\n")
        for j in missing:
            out.write(f"% not in the table: {j.path.name}: {j.status}\n")
    elif fmt == "csv":
        writer = csv.writer(out)
        ucols = uncertainty_columns(jobs)
        writer.writerow(["label", "seeds"] + [f"{c}_{s}" for c in TABLE1 for s in ("mean", "std")]
                        + ["d_abs_rel", "d_abs_rel_lo", "d_abs_rel_hi", "significant", "baseline"] + [f"{c}_{s}" for c in ucols for s in ("mean", "std")])
        for r in rows:
            v = r.versus
            stats = [f"{x:.6f}" if x == x else "" for c in TABLE1 for x in (r.mean.get(c, float("nan")), r.std.get(c, float("nan")))]
            diff = [f"{v.mean:.6f}", f"{v.lo:.6f}", f"{v.hi:.6f}", int(v.significant)] if v else ["", "", "", ""]
            ustats = [f"{x:.6f}" if x == x else "" for c in ucols for x in (r.mean.get(c, float("nan")), r.std.get(c, float("nan")))]
            writer.writerow([r.label, r.n, *stats, *diff, int(r.is_baseline), *ustats])
    else:
        raise ValueError(f"format must be markdown, latex or csv, got {fmt!r}")
    return out.getvalue()


def render_uncertainty(jobs: list[Job], fmt: str = "markdown", baseline: str | None = None) -> str:
    """The uncertainty table: one line per row and source, AUSE/AURG (mean ± std over seeds) for
    AbsRel, RMSE and δ<1.25, and with ``baseline`` the paired bootstrap interval of the per-image
    AUSE (AbsRel) difference to the baseline row's same source — or, where the baseline has no such
    source (a volume source against the continuous head), to its ``post``, the source every head
    has (marked "vs post"). Empty when no job scored one."""
    from depthbins.metrics.sparsification import UNCERTAINTY_METRICS

    columns = uncertainty_columns(jobs)
    if not columns or fmt != "markdown":
        return ""
    rows = seed_rows(jobs, None)
    base = next((r for r in rows if baseline and _matches(r, baseline)), None)
    sources = list(dict.fromkeys(c.split("/", 1)[1] for c in columns))
    labels = {"abs_rel": "AbsRel", "rmse": "RMSE", "a1": "1−δ<1.25"}
    head = ["run", "source", "seeds"] + [f"{k} {labels[m]}" for m in UNCERTAINTY_METRICS for k in ("AUSE", "AURG")]
    if base is not None:
        head.append(f"Δ AUSE AbsRel vs {base.label} (95 % CI)")
    out = io.StringIO()
    out.write("\nUncertainty (sparsification, Poggi et al. 2020: AUSE lower is better, AURG higher):\n\n")
    out.write("| " + " | ".join(head) + " |\n|---|---|---:|" + "---:|" * (len(head) - 3) + "\n")
    for r in rows:
        for src in sources:
            keys = [f"{k}_{m}/{src}" for m in UNCERTAINTY_METRICS for k in ("ause", "aurg")]
            if not any(k in r.mean for k in keys):
                continue
            n = sum(1 for j in r.jobs if keys[0] in j.metrics)
            cells = [r.label, src, str(n)] + [("–" if k not in r.mean else f"{r.mean[k]:.4f} ± {r.std[k]:.4f}" if n > 1 else f"{r.mean[k]:.4f}")
                                              for k in keys]
            if base is not None:
                if r is base:
                    cells.append("baseline")
                else:
                    own = f"ause_abs_rel/{src}" in base.mean
                    against = f"ause_abs_rel/{src}" if own else "ause_abs_rel/post"
                    v = paired_difference(r, base, f"ause_abs_rel/{src}", base_metric=against) if own or against in base.mean else None
                    cells.append("–" if v is None else f"{v.mean:+.4f} [{v.lo:+.4f}, {v.hi:+.4f}]" + (" ✓" if v.significant else "")
                                 + ("" if own else " (vs post)"))
            out.write("| " + " | ".join(cells) + " |\n")
    return out.getvalue()


def needs_seed_table(jobs: list[Job], baseline: str | None) -> bool:
    return bool(baseline) or any(r.n > 1 for r in group_by_seed(jobs))


def render_any(jobs: list[Job], fmt: str = "markdown", baseline: str | None = None) -> str:
    """The multi-seed table when jobs repeat over seeds (or a baseline is asked for), else the plain one."""
    table = render_seeds(jobs, fmt, baseline=baseline) if needs_seed_table(jobs, baseline) else render(jobs, fmt)
    return table + render_uncertainty(jobs, fmt, baseline)


def write_report(sweep_dir, out_dir: str | Path | None = None, baseline: str | None = None) -> dict[str, Path]:
    """report.md/.tex/.csv of one sweep (or a list of sweeps, see :func:`collect_many`) in ``out_dir``
    (default: the sweep directory; for several, their common parent)."""
    jobs = collect_many(sweep_dir)
    if out_dir is None:
        dirs = [Path(sweep_dir)] if isinstance(sweep_dir, (str, Path)) else [Path(d) for d in sweep_dir]
        out_dir = dirs[0] if len(dirs) == 1 else Path(os.path.commonpath([d.resolve() for d in dirs]))
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = {}
    for fmt, ext in (("markdown", "md"), ("latex", "tex"), ("csv", "csv")):
        paths[fmt] = out_dir / f"report.{ext}"
        atomic_write_text(paths[fmt], render_any(jobs, fmt, baseline))
    return paths
