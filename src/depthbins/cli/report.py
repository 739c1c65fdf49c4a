"""``depthbins-report <sweep dir>``: a multirun as the paper's Table 1 / Table 2 (markdown, LaTeX, CSV).

    depthbins-report logs/train/multiruns/2026-12-13_10-00-00
Writes report.md, report.tex and report.csv into the sweep directory (or --out) and prints the
markdown. Rows are labelled by the overrides that distinguish them; failed jobs are listed.
"""

from __future__ import annotations

import argparse
import sys


def main(argv: list[str] | None = None) -> None:
    from depthbins.report import collect, render, write_report

    ap = argparse.ArgumentParser(prog="depthbins-report", description=__doc__.split("\n")[0])
    ap.add_argument("sweep_dir")
    ap.add_argument("--out", default=None, help="folder for report.{md,tex,csv} (default: the sweep directory)")
    args = ap.parse_args(argv)
    try:
        paths = write_report(args.sweep_dir, args.out)
    except FileNotFoundError as err:
        sys.exit(f"depthbins-report: {err}")
    print(render(collect(args.sweep_dir), "markdown"))
    print("wrote " + ", ".join(str(p) for p in paths.values()))


if __name__ == "__main__":
    main()
