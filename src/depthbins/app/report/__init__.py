"""``depthbins-report``: collecting a multirun sweep into the layout of the paper's Table 1 / Table 2.

Every job directory (``<sweep>/<n>/`` with ``.hydra/overrides.yaml``) becomes a row labelled by the
overrides that distinguish it from the other jobs. Best values per column are bold (lowest error,
highest accuracy). Jobs that failed or produced no metrics are listed under the table, never hidden.

**Multi-seed studies.** Jobs that differ only in ``seed`` form one row: each metric as mean ± std
over the seeds (sample std), with the number of seeds. With ``baseline=<k=v,…>`` (the row whose
overrides include those), every other row gets a **paired** comparison of AbsRel with it: the
per-image differences ``AbsRel_row(s, i) − AbsRel_baseline(s, i)`` over the seeds ``s`` both rows
ran and the test images ``i`` (``per_image.csv`` of each job), their mean, and a two-way bootstrap
95 % interval that resamples seeds and images (:func:`~depthbins.app.report.statistics.paired_difference`). Only a difference
whose interval excludes 0 is marked (✓); with one seed the interval covers the images only, and the
table says so.

:mod:`~depthbins.app.report.collect` (jobs and their state), :mod:`~depthbins.app.report.statistics`
(seed groups, the paired bootstrap) and :mod:`~depthbins.app.report.render` (Markdown / LaTeX / CSV).
"""

from __future__ import annotations

from depthbins.app.report.collect import Job, collect, collect_many, job_state, process_alive
from depthbins.app.report.render import render, render_any, render_seeds, render_uncertainty, write_report
from depthbins.app.report.statistics import Comparison, Row, group_by_seed, paired_difference, seed_rows

__all__ = ["Comparison", "Job", "Row", "collect", "collect_many", "group_by_seed", "job_state", "paired_difference", "process_alive", "render", "render_any",
           "render_seeds", "render_uncertainty", "seed_rows", "write_report"]
