"""The CPU-scale reproduction of Tables 1 and 2: sweep ``experiment/mini_*`` rows over seeds, report.

    python -m studies.mini_tables --rows mini_t1_monodepth2,mini_t1_ud32,mini_t1_sid32,mini_t1_addv32 --seeds 0,1,2 --parallel 2
    python -m studies.mini_tables --rows 'glob(mini_*)' --seeds 0,1,2          # every row of both tables

Runs ``depthbins-train -m`` sweeps (the real entry point, CSV logger, wandb off) - with
``--parallel P``, P sweeps side by side, each with one CPU thread and every P-th row (on a 2-core
machine two one-thread jobs finish sooner than one two-thread job after the other) - then
``depthbins-report --baseline experiment=<first row>`` on all of them, and writes ``docs/results.md``: the
command, the machine, the wall time and the report as generated (mean ± std over seeds, paired
bootstrap intervals of the AbsRel difference to the baseline row). ``make mini-core`` and
``make mini-tables`` call this script.
"""

from __future__ import annotations

import argparse
import os
import platform
import shlex
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
BIN = Path(sys.executable).parent


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--rows", required=True, help="comma-separated experiment names, or glob(...)")
    ap.add_argument("--seeds", default="0,1,2")
    ap.add_argument("--sweep-dir", default=None, help="default: logs/mini/<time>")
    ap.add_argument("--out", default=str(ROOT / "docs" / "results.md"), help="the markdown file to write ('' writes none)")
    ap.add_argument("--parallel", type=int, default=1, help="sweeps side by side, one CPU thread each (rows split among them)")
    ap.add_argument("--baseline", default=None, help="k=v of the baseline row (default: experiment=<first row>)")
    ap.add_argument("overrides", nargs="*", help="extra Hydra overrides for every job (e.g. trainer.max_steps=20 for a smoke test)")
    args = ap.parse_args()
    if len(args.seeds.split(",")) < 2:
        sys.exit("mini_tables: give at least two seeds (--seeds 0,1,2); one seed cannot tell a ranking from noise")
    if args.rows.startswith("glob("):
        names = sorted(p.stem for p in (ROOT / "conf" / "experiment").glob(args.rows[5:-1].strip("'\"") + ".yaml"))
    else:
        names = [n for n in args.rows.split(",") if n]
    missing = [n for n in names if not (ROOT / "conf" / "experiment" / f"{n}.yaml").is_file()]
    if not names or missing:
        sys.exit(f"mini_tables: --rows {args.rows!r} names no experiment under conf/experiment" + (f" ({', '.join(missing)})" if missing else ""))
    first = next((n for n in names if "monodepth2" in n), names[0]) if args.rows.startswith("glob(") else names[0]
    baseline = args.baseline or f"experiment={first}"
    sweep = Path(args.sweep_dir or ROOT / "logs" / "mini" / time.strftime("%Y-%m-%d_%H-%M-%S"))
    parts = max(1, min(args.parallel, len(names)))  # rows split among the side-by-side sweeps, every seed in each
    env = {**os.environ, "WANDB_MODE": "offline"}
    if parts > 1:
        env.update(OMP_NUM_THREADS="1", MKL_NUM_THREADS="1")
    dirs = [sweep] if parts == 1 else [sweep / f"part{k}" for k in range(parts)]
    t0 = time.perf_counter()
    procs = []
    for k, d in enumerate(dirs):
        train = [str(BIN / "depthbins-train"), "-m", f"experiment={','.join(names[k::parts])}", f"seed={args.seeds}", "logger=csv",
                 f"hydra.sweep.dir={d}", *args.overrides]
        print("$ " + shlex.join(train), flush=True)
        log = None
        if parts > 1:  # side-by-side sweeps would interleave their output: one log file each
            sweep.mkdir(parents=True, exist_ok=True)
            log = open(sweep / f"part{k}.log", "w")
            print(f"  (output in {sweep / f'part{k}.log'})", flush=True)
        procs.append((subprocess.Popen(train, env=env, cwd=ROOT, stdout=log, stderr=subprocess.STDOUT if log else None), log))
    code = 0
    for proc, log in procs:
        code = max(code, proc.wait())
        if log:
            log.close()
    minutes = (time.perf_counter() - t0) / 60
    print(f"sweep(s) exited {code} after {minutes:.1f} min", flush=True)
    report = [str(BIN / "depthbins-report"), *map(str, dirs), "--out", str(sweep), "--baseline", baseline]
    print("$ " + shlex.join(report), flush=True)
    out = subprocess.run(report, env=env, cwd=ROOT, capture_output=True, text=True)
    sys.stdout.write(out.stdout)
    sys.stderr.write(out.stderr)
    if out.returncode != 0:
        sys.exit(f"mini_tables: depthbins-report exited {out.returncode}")
    if args.out:
        command = "python -m studies.mini_tables " + shlex.join(["--rows", args.rows, "--seeds", args.seeds, *(["--parallel", str(parts)] if parts > 1 else []), *args.overrides])
        text = (
            "# Mini reproduction of Tables 1 and 2 (generated)\n\n"
            f"```bash\n{command}\n```\n\n"
            f"Written by `{command}` on {time.strftime('%Y-%m-%d')}: "
            f"{platform.machine()}, {os.cpu_count()} CPU cores, {minutes:.0f} min for the sweep "
            f"(exit {code}). Each row is an `experiment/mini_*` file: its Table 1/2 row at the main job's scale "
            "(`experiment/_mini.yaml`: synthetic KITTI-format data, 64×192, batch 4, 3 epochs, Adam 1e-4, "
            "no ImageNet weights); rows that differ only in `seed` are one line, mean ± std over seeds; "
            f"the last columns compare each row with `{baseline}`, paired over test images and seeds "
            "(bootstrap 95 % interval of the AbsRel difference; only intervals that exclude 0 are marked).\n\n"
            "Do not read these numbers as the paper's: the data are synthetic streets, the budget a few "
            "hundred steps. They say which differences this budget can tell apart from seed noise.\n\n"
            f"```\n$ {shlex.join(report)}\n```\n\n{out.stdout}\n"
        )
        Path(args.out).parent.mkdir(parents=True, exist_ok=True)
        tmp = Path(args.out).with_suffix(".tmp")
        tmp.write_text(text)
        tmp.replace(args.out)
        print(f"wrote {args.out}")
    sys.exit(1 if code else 0)


if __name__ == "__main__":
    main()
