"""Seed statistics: jobs that differ only in ``seed`` form a :class:`Row` (mean ± sample std per
metric), and a row's **paired** comparison with a baseline row — the per-image AbsRel differences
over the seeds both ran and the images both saw, with a two-way bootstrap 95 % interval that
resamples seeds and images (:func:`paired_difference`)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from depthbins.app.report.collect import Job, distinguishing_keys
from depthbins.metrics.depth_errors import METRIC_NAMES

ERRORS = METRIC_NAMES[:4]  # lower is better
ACCURACIES = METRIC_NAMES[4:]  # higher is better
TABLE1 = ERRORS + ACCURACIES
TABLE2 = ("abs_rel", "rmse", "a1")


def best(rows: list[Job], column: str) -> float | None:
    values = [j.metrics[column] for j in rows if column in j.metrics]
    if not values:
        return None
    return min(values) if column in ERRORS else max(values)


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
    median_twin: bool = False  # the median-scaled metrics of a row evaluated without median scaling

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
        for c in (*TABLE1, *uncertainty_columns(row.jobs), *calibration_columns(row.jobs)):
            values = [j.metrics[c] for j in row.jobs if c in j.metrics]
            if values:
                row.mean[c] = float(np.mean(values))
                row.std[c] = float(np.std(values, ddof=1)) if len(values) > 1 else 0.0
    out = []
    for row in groups.values():
        out.append(row)
        twin = median_scaled_row(row)
        if twin is not None:
            out.append(twin)
    return out


MEDIAN_SCALED = "median_scaled/"


def median_scaled_row(row: Row) -> Row | None:
    """For a row evaluated without median scaling (a metric or stereo model, whose metrics.json
    also holds ``median_scaled/<metric>``), the same jobs' median-scaled metrics as a row of their
    own (``<label> · median-scaled``), to read beside the unscaled one; ``None`` otherwise."""
    import numpy as np

    twin = Row(f"{row.label} · median-scaled", row.overrides, row.jobs, median_twin=True)
    for c in TABLE1:
        values = [j.metrics[MEDIAN_SCALED + c] for j in row.jobs if MEDIAN_SCALED + c in j.metrics]
        if values:
            twin.mean[c] = float(np.mean(values))
            twin.std[c] = float(np.std(values, ddof=1)) if len(values) > 1 else 0.0
    return twin if twin.mean else None


def uncertainty_columns(jobs: list[Job]) -> list[str]:
    """The ``ause_<metric>/<source>`` / ``aurg_…`` keys any of ``jobs`` recorded, in table order."""
    from depthbins.app.results import uncertainty_keys

    sources = sorted({k.split("/", 1)[1] for j in jobs for k in j.metrics if k.startswith(("ause_", "aurg_"))}, key=_source_order)
    present = {k for j in jobs for k in j.metrics}
    return [k for k in uncertainty_keys(sources) if k in present]


def calibration_columns(jobs: list[Job]) -> list[str]:
    """The ``cover<level>/<source>`` and ``nll/<source>`` keys any of ``jobs`` recorded (:mod:`depthbins.metrics.calibration`)."""
    return sorted({k for j in jobs for k in j.metrics if k.startswith(("cover", "nll/"))})


def _source_order(name: str) -> tuple[int, str]:
    from depthbins.uncertainty.sources import SOURCES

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
        matches = [r for r in rows if _matches(r, baseline) and not r.median_twin]
        if len(matches) != 1:
            found = "no row" if not matches else f"{len(matches)} rows"
            raise ValueError(f"baseline={baseline!r} matches {found}; rows: " + "; ".join(r.label for r in rows))
        base = matches[0]
        base.is_baseline = True
        for r in rows:
            if r is not base and not r.median_twin:  # a median-scaled twin has no per-image rows of its own
                r.versus = paired_difference(r, base)
    return rows
