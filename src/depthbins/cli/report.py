"""``depthbins-report <sweep dir>``: a multirun as the paper's Table 1 / Table 2 (markdown, LaTeX, CSV).

    depthbins-report logs/train/multiruns/2026-12-13_10-00-00
    depthbins-report sweep_a sweep_b --out merged/        # several sweeps as one table

Writes report.md, report.tex and report.csv into the sweep directory (or --out) and prints the
markdown. Rows are labelled by the overrides that distinguish them; failed jobs are listed. Jobs
that differ only in ``seed`` form one row (mean ± std); ``--baseline experiment=mini_monodepth2``
adds every row's paired AbsRel difference to that row with a bootstrap 95 % interval.
"""

from __future__ import annotations

import argparse
import sys


def main(argv: list[str] | None = None) -> None:
    from depthbins.app.report import collect_many, render_any, write_report

    ap = argparse.ArgumentParser(prog="depthbins-report", description=__doc__.split("\n")[0])
    ap.add_argument("sweep_dir", nargs="+", help="one sweep directory, or several whose jobs form one table")
    ap.add_argument("--out", default=None, help="folder for report.{md,tex,csv} (default: the sweep directory; for several, their common parent)")
    ap.add_argument("--baseline", default=None, help="k=v[,k2=v2]: the row every other one is compared with (paired AbsRel, bootstrap 95 %% interval)")
    args = ap.parse_args(argv)
    try:
        paths = write_report(args.sweep_dir, args.out, args.baseline)
    except (FileNotFoundError, ValueError) as err:
        sys.exit(f"depthbins-report: {err}")
    jobs = collect_many(args.sweep_dir)
    print(render_any(jobs, "markdown", args.baseline))
    for job in jobs:
        for note in job.notes:
            print(f"depthbins-report: warning: {job.path}: {note}", file=sys.stderr)
    print("wrote " + ", ".join(str(p) for p in paths.values()))


if __name__ == "__main__":
    main()
