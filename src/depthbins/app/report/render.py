"""Rendering a sweep as the paper's Table 1 / Table 2: Markdown, LaTeX and CSV, the plain table
(one row per job) or the multi-seed one (one row per group of seeds, with the paired comparison),
and the uncertainty table; :func:`write_report` writes all three formats."""

from __future__ import annotations

import csv
import io
import os
from pathlib import Path

from depthbins.app.report.collect import Job, collect_many, distinguishing_keys
from depthbins.app.report.statistics import ERRORS, TABLE1, TABLE2, _matches, best, group_by_seed, paired_difference, seed_rows, uncertainty_columns
from depthbins.files import atomic_write_text
from depthbins.metrics.depth_errors import METRIC_LABELS, METRIC_LATEX, SPARSIFICATION_LABELS


def _label(job: Job, keys: list[str]) -> str:
    return ", ".join(f"{k}={job.overrides[k]}" for k in keys if k in job.overrides) or job.path.name


def layout_for(jobs: list[Job]) -> tuple[str, ...]:
    experiments = [j.overrides.get("experiment", "") for j in jobs]
    return TABLE2 if experiments and all(e.startswith("t2_") for e in experiments) else TABLE1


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
        out.write("| run | " + " | ".join(METRIC_LABELS[c] for c in columns) + " |\n")
        out.write("|---|" + "---:|" * len(columns) + "\n")
        for j in done:
            out.write(f"| {_label(j, keys)} | " + " | ".join(cell(j, c, lambda t: f"**{t}**") for c in columns) + " |\n")
        out.write(_warnings(jobs))
        out.write(_requeues(jobs, keys))
        if missing:
            out.write("\nNot in the table:\n")
            for j in missing:
                out.write(f"- {j.path.name} ({_label(j, keys)}): {j.status}{': ' + j.error if j.error else ''}\n")
    elif fmt == "latex":
        out.write("\\begin{tabular}{l" + "c" * len(columns) + "}\n\\toprule\n")
        out.write("run & " + " & ".join(METRIC_LATEX[c] for c in columns) + " \\\\\n\\midrule\n")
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


def _requeues(jobs: list[Job], keys) -> str:
    """A line per job that a time limit or pre-emption requeued (each time it resumed its own run)."""
    lines = [f"- {j.path.name} ({_label(j, keys)}): {j.status}, requeued {len(j.requeues)}x (at step{'s' if len(j.requeues) > 1 else ''} "
             f"{', '.join(str(s) for s in j.requeues)})" for j in jobs if j.requeues]
    return ("\nRequeued at a time limit or pre-emption (each resumed its run):\n" + "\n".join(lines) + "\n") if lines else ""


def _warnings(jobs: list[Job], prefix: str = "- ") -> str:
    """A line per job in the table with something the table cannot show (:attr:`Job.notes`)."""
    lines = [f"{prefix}{j.path.name} ({', '.join(f'{k}={v}' for k, v in j.overrides.items())}): {'; '.join(j.notes)}" for j in jobs if j.metrics and j.notes]
    return ("\nWarnings:\n" + "\n".join(lines) + "\n") if lines else ""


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
        head = ["run", "seeds"] + [METRIC_LABELS[c] for c in columns] + ([f"Δ AbsRel vs {base_label} (95 % CI)"] if base_label else [])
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
        head = ["run", "seeds"] + [METRIC_LATEX[c] for c in columns] + ([r"$\Delta$ AbsRel (95\,\% CI)"] if base_label else [])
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
    head = ["run", "source", "seeds"] + [f"{k} {SPARSIFICATION_LABELS[m]}" for m in UNCERTAINTY_METRICS for k in ("AUSE", "AURG")]
    if base is not None:
        head += [f"Δ AUSE {SPARSIFICATION_LABELS[m]} vs {base.label} (95 % CI)" for m in UNCERTAINTY_METRICS]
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
                for m in UNCERTAINTY_METRICS:
                    if r is base:
                        cells.append("baseline")
                        continue
                    own = f"ause_{m}/{src}" in base.mean
                    against = f"ause_{m}/{src}" if own else f"ause_{m}/post"
                    v = paired_difference(r, base, f"ause_{m}/{src}", base_metric=against) if own or against in base.mean else None
                    cells.append("–" if v is None else f"{v.mean:+.4f} [{v.lo:+.4f}, {v.hi:+.4f}]" + (" ✓" if v.significant else "")
                                 + ("" if own else " (vs post)"))
            out.write("| " + " | ".join(cells) + " |\n")
    return out.getvalue() + render_calibration(rows)


def render_calibration(rows) -> str:
    """The calibration table (markdown): one line per row and calibrated source, the coverage of the
    central 50 / 80 / 95 % intervals and the NLL in metres (mean ± std over seeds); empty when no
    job recorded one (:mod:`depthbins.metrics.calibration`)."""
    from depthbins.metrics.calibration import REPORTED, level_name

    keys = lambda src: [f"cover{level_name(p)}/{src}" for p in REPORTED] + [f"nll/{src}"]  # noqa: E731
    sources = list(dict.fromkeys(k.split("/", 1)[1] for r in rows for k in r.mean if k.startswith("cover50/")))
    if not sources:
        return ""
    out = io.StringIO()
    out.write("\nCalibration in metres (share of ground-truth pixels inside the central intervals; nominal 0.50 / 0.80 / 0.95; NLL lower is better):\n\n")
    out.write("| run | source | seeds | " + " | ".join([f"in {level_name(p)} %" for p in REPORTED] + ["NLL"]) + " |\n|---|---|---:|"
              + "---:|" * (len(REPORTED) + 1) + "\n")
    for r in rows:
        for src in sources:
            ks = keys(src)
            if ks[0] not in r.mean:
                continue
            n = sum(1 for j in r.jobs if ks[0] in j.metrics)
            cells = [r.label, src, str(n)] + [("–" if k not in r.mean else f"{r.mean[k]:.3f} ± {r.std[k]:.3f}" if n > 1 else f"{r.mean[k]:.3f}") for k in ks]
            out.write("| " + " | ".join(cells) + " |\n")
    return out.getvalue()


def needs_seed_table(jobs: list[Job], baseline: str | None) -> bool:
    return bool(baseline) or any(r.n > 1 for r in group_by_seed(jobs))


def render_any(jobs: list[Job], fmt: str = "markdown", baseline: str | None = None) -> str:
    """The multi-seed table when jobs repeat over seeds (or a baseline is asked for), else the plain one."""
    table = render_seeds(jobs, fmt, baseline=baseline) if needs_seed_table(jobs, baseline) else render(jobs, fmt)
    return table + render_uncertainty(jobs, fmt, baseline)


def write_report(sweep_dir, out_dir: str | Path | None = None, baseline: str | None = None) -> dict[str, Path]:
    """report.md/.tex/.csv of one sweep (or a list of sweeps, see :func:`~depthbins.app.report.collect.collect_many`) in ``out_dir``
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
