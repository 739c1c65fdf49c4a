"""The volume's uncertainty against the methods that learn one (docs/uncertainty.md, issue 37).

    python -m studies.uncertainty_trained --sweep-dir logs/uncertainty_trained --seeds 0,1,2

At the main job's scale (``experiment/_mini.yaml``: synthetic KITTI-format data, 64×192, batch 4,
ResNet-18 from scratch, Adam 1e-4; ``trainer.max_epochs`` as given, 2 by default like the earlier
uncertainty study), over the seeds, two lanes side by side (one CPU thread each):

- lane 0: the continuous head (Monodepth2's; its ``post``), with ``trained_uncertainty=log``, and with
  ``trained_uncertainty=drop``;
- lane 1: ADDV-32 (its volume's sources and ``post``), with ``trained_uncertainty=log``, the ADDV-32
  Self-Teaching student of the ADDV-32 run of its seed, and the continuous student of the
  continuous run of its seed (it waits for lane 0's first sweep).

Every sweep is a ``depthbins-train -m … seed=<seeds>`` (the real entry point; its test at the end
scores ``model.uncertainty=all``: every source the model has, with calibration). Then Boot: for each
head and for each Log row, ``depthbins-eval`` on the first seed's checkpoint with the others as its
ensemble (``boot``, ``boot+log``), and ``depthbins-report`` over every sweep with the continuous head
as baseline (paired per-image intervals for AUSE AbsRel, RMSE and δ). Writes ``report.md`` in the sweep
directory and ``boot.json`` beside it; ``--out`` copies both into ``studies/records/uncertainty/``;
``--figure <png>`` draws the reliability diagram of a finished sweep directory, ``--compare`` prints
the paired comparisons the reading rests on (Self's σ against the volume that taught it, …),
``--boot`` runs only the Boot evaluations; with ``--runs`` these three read a folder of single
runs named ``<row>_seed<k>`` instead (one ``depthbins-train hydra.run.dir=…`` per row and seed).
"""

from __future__ import annotations

import argparse
import json
import os
import shlex
import shutil
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
BIN = Path(sys.executable).parent
CONT, ADDV = "experiment=mini_t1_monodepth2", "experiment=mini_t1_addv32"


def lanes(sweep: Path) -> list[list[tuple[str, list[str], str | None]]]:
    """``[(sweep name, overrides, the sweep it waits for)]`` per lane."""
    teacher = lambda name: f"teacher={sweep / name}/${{seed}}/checkpoints/last.ckpt"  # noqa: E731 - job k of a seed-only sweep is seed k
    return [
        [("continuous", [CONT, "trained_uncertainty=none"], None),
         ("continuous_log", [CONT, "trained_uncertainty=log"], None),
         ("continuous_drop", [CONT, "trained_uncertainty=drop"], None)],
        [("addv32", [ADDV, "trained_uncertainty=none"], None),
         ("addv32_log", [ADDV, "trained_uncertainty=log"], None),
         ("addv32_self", [ADDV, "trained_uncertainty=self", teacher("addv32")], None),
         ("continuous_self", [CONT, "trained_uncertainty=self", teacher("continuous")], "continuous")],
    ]


def wait_for(sweep: Path, seeds: list[str], timeout_s: float = 4 * 3600) -> None:
    t0 = time.time()
    while True:
        done = [sweep / str(k) / "checkpoints" / "last.ckpt" for k in range(len(seeds))]
        status = [sweep / str(k) / "status.json" for k in range(len(seeds))]
        if all(p.is_file() for p in done) and all(s.is_file() and json.loads(s.read_text()).get("status") == "completed" for s in status):
            return
        if time.time() - t0 > timeout_s:
            sys.exit(f"uncertainty_trained: {sweep} did not complete within {timeout_s / 3600:.1f} h")
        time.sleep(20)


def run_lane(k: int, lane, sweep: Path, seeds: str, extra: list[str], env: dict) -> int:
    code = 0
    with open(sweep / f"lane{k}.log", "a") as log:
        for name, overrides, after in lane:
            if after:
                wait_for(sweep / after, seeds.split(","))
            cmd = [str(BIN / "depthbins-train"), "-m", *overrides, f"seed={seeds}", "logger=csv", "model.uncertainty=all",
                   f"hydra.sweep.dir={sweep / name}", *extra]
            log.write("$ " + shlex.join(cmd) + "\n")
            log.flush()
            t0 = time.perf_counter()
            code = max(code, subprocess.run(cmd, env=env, cwd=ROOT, stdout=log, stderr=subprocess.STDOUT).returncode)
            log.write(f"# {name}: {(time.perf_counter() - t0) / 60:.1f} min, exit {code}\n")
            log.flush()
    return code


#: The Boot evaluations: ``(row, sources)``, each over the row's seeds as one ensemble.
BOOTS = (("continuous", "[boot]"), ("addv32", "[boot]"), ("continuous_log", "[boot,boot+log]"), ("addv32_log", "[boot,boot+log]"))


def run_folders(sweep: Path, name: str, seeds: list[str], runs: bool = False) -> list[Path]:
    """The row's job folders, one per seed: ``<sweep>/<name>/<k>`` of a sweep, or with ``runs``
    the single runs ``<sweep>/<name>_seed<seed>``."""
    return [sweep / f"{name}_seed{seed}" if runs else sweep / name / str(k) for k, seed in enumerate(seeds)]


def boot(sweep: Path, name: str, seeds: list[str], sources: str, env: dict, runs: bool = False) -> dict:
    ckpts = [folder / "checkpoints" / "last.ckpt" for folder in run_folders(sweep, name, seeds, runs)]
    cmd = [str(BIN / "depthbins-eval"), f"ckpt_path={ckpts[0]}", f"ensemble=[{','.join(map(str, ckpts[1:]))}]", f"uncertainty={sources}"]
    print("$ " + shlex.join(cmd), flush=True)
    out = subprocess.run(cmd, env=env, cwd=ROOT, capture_output=True, text=True)
    if out.returncode != 0:
        sys.stderr.write(out.stderr[-3000:])
        return {"error": out.stderr[-500:]}
    folder = sorted(ckpts[0].parent.glob("last.eval*"), key=lambda p: p.stat().st_mtime)[-1]
    return {"command": shlex.join(cmd), "metrics": json.loads((folder / "metrics.json").read_text())["metrics"]}


def coverage_curves(sweep: Path, runs: bool = False) -> dict[str, list[list[float]]]:
    """``{"<row>: <source>": [coverage at each calibration level, one list per seed]}`` of every
    calibrated source of every row, and the Boot evaluations' of ``boot.json`` (one list each);
    ``runs``: ``sweep`` is a folder of single runs named ``<row>_seed<k>``."""
    from depthbins.metrics.calibration import LEVELS, level_name

    curves: dict[str, list[list[float]]] = {}
    for lane in lanes(sweep):
        for name, _, _ in lane:
            for metrics_file in sorted(sweep.glob(f"{name}_seed*/metrics.json") if runs else (sweep / name).glob("*/metrics.json")):
                metrics = json.loads(metrics_file.read_text())["metrics"]
                for key in metrics:
                    if key.startswith("test/cover50/"):
                        src = key.split("/", 2)[2]
                        curves.setdefault(f"{name}: {src}", []).append([metrics[f"test/cover{level_name(p)}/{src}"] for p in LEVELS])
    boots = json.loads((sweep / "boot.json").read_text())["boot"] if (sweep / "boot.json").is_file() else {}
    for name, result in boots.items():
        for key in result.get("metrics", {}):
            if key.startswith("test/cover50/"):
                src = key.split("/", 2)[2]
                curves[f"{name}: {src} (3 seeds as one ensemble)"] = [[result["metrics"][f"test/cover{level_name(p)}/{src}"] for p in LEVELS]]
    return curves


def figure(sweep: Path, out: Path, runs: bool = False) -> Path:
    """The reliability diagram of :func:`coverage_curves` (coverage averaged over the seeds), as
    ``out`` (a PNG)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    from depthbins.metrics.calibration import LEVELS

    curves = coverage_curves(sweep, runs)
    fig, ax = plt.subplots(figsize=(8, 6))
    colours = plt.cm.tab20(np.linspace(0, 1, 20))
    for k, (label, runs) in enumerate(curves.items()):
        ax.plot(LEVELS, np.mean(runs, 0), "s--" if "ensemble" in label else "o-", ms=3, color=colours[(2 * k) % 20 + (k // 10)],
                label=label + (f" ({len(runs)} seeds)" if len(runs) > 1 else ""))
    ax.plot([0, 1], [0, 1], "k--", lw=1, label="calibrated")
    ax.set_xlabel("nominal coverage of the central interval")
    ax.set_ylabel("share of ground-truth pixels inside (mean over seeds)")
    ax.set_xlim(0, 1)
    ax.set_ylim(0, 1)
    ax.legend(fontsize=6, loc="center left", bbox_to_anchor=(1.02, 0.5))
    ax.set_title("Calibration in metres, test split (synthetic KITTI-format, 64×192)", fontsize=9)
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    return out


#: The paired comparisons the reading needs that the report's one-baseline table does not give:
#: ``(row sweep, its source, against sweep, its source)``.
COMPARISONS = (
    ("addv32_self", "self", "addv32", "depth_std"),   # Self-Teaching's σ against the volume it was taught by
    ("continuous_self", "self", "continuous", "post"),
    ("addv32", "depth_std", "continuous", "post"),
    ("addv32", "depth_std", "addv32", "post"),
    ("addv32_log", "log", "addv32", "depth_std"),
    ("continuous_log", "log", "continuous", "post"),
    ("continuous_drop", "drop", "continuous", "post"),
    ("addv32", "depth_std", "continuous_log", "log"),  # the volume, free, against the continuous head's learned σ
    ("addv32", "depth_std", "continuous_self", "self"),  # … against the continuous head's Self-Teaching σ
    ("addv32", "depth_std", "continuous_drop", "drop"),
)


def run_rows(folder: Path) -> dict:
    """Single runs named ``<row>_seed<k>`` in one folder (``depthbins-train hydra.run.dir=…``, one
    per seed, as when a study's rows are run job by job) grouped into the report's rows by ``<row>``."""
    import re

    from depthbins.app.report.collect import collect
    from depthbins.app.report.statistics import Row

    rows: dict = {}
    for job in collect(folder):
        match = re.fullmatch(r"(.+)_seed(\d+)", job.path.name)
        if match and job.metrics:
            job.overrides.setdefault("seed", match.group(2))
            rows.setdefault(match.group(1), Row(match.group(1), {}, [])).jobs.append(job)
    return rows


def compare(sweep: Path, runs: bool = False) -> list[dict]:
    """Each of :data:`COMPARISONS` for AUSE AbsRel, RMSE and δ<1.25: the mean per-image difference
    (row − against) over the seeds and test images both have, with the report's two-way bootstrap
    95 % interval (:func:`depthbins.app.report.statistics.paired_difference`). ``runs``: ``sweep``
    is a folder of single runs (:func:`run_rows`); comparisons of rows it lacks are left out."""
    from depthbins.app.report.collect import collect_many
    from depthbins.app.report.statistics import group_by_seed, paired_difference
    from depthbins.metrics.sparsification import UNCERTAINTY_METRICS

    if runs:
        rows = run_rows(sweep)
    else:
        rows = {r.jobs[0].path.parent.name: r for r in group_by_seed(collect_many([sweep / n for lane in lanes(sweep) for n, _, _ in lane])) if r.jobs}
    out = []
    for a, src_a, b, src_b in COMPARISONS:
        if a not in rows or b not in rows:
            continue
        for m in UNCERTAINTY_METRICS:
            v = paired_difference(rows[a], rows[b], f"ause_{m}/{src_a}", base_metric=f"ause_{m}/{src_b}")
            out.append({"row": f"{a}:{src_a}", "against": f"{b}:{src_b}", "metric": f"ause_{m}", **(
                {"mean": v.mean, "lo": v.lo, "hi": v.hi, "seeds": v.seeds, "images": v.images, "resolved": v.significant} if v else {"mean": None})})
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--sweep-dir", default=None, help="default: logs/uncertainty_trained/<time>")
    ap.add_argument("--seeds", default="0,1,2")
    ap.add_argument("--epochs", type=int, default=2)
    ap.add_argument("--out", default="", help="a folder to copy report.md and boot.json into (e.g. studies/records/uncertainty)")
    ap.add_argument("--compare", action="store_true", help="only print the paired comparisons of an existing --sweep-dir (as JSON)")
    ap.add_argument("--runs", action="store_true", help="with --compare, --boot or --figure: --sweep-dir is a folder of single runs named <row>_seed<k>")
    ap.add_argument("--boot", action="store_true", help="only run the Boot evaluations of an existing --sweep-dir and write its boot.json")
    ap.add_argument("--figure", default="", help="only draw the reliability diagram of an existing --sweep-dir into this PNG")
    ap.add_argument("overrides", nargs="*", help="extra Hydra overrides for every job (trainer.max_steps=3 for a smoke run)")
    args = ap.parse_args()
    sweep = Path(args.sweep_dir or ROOT / "logs" / "uncertainty_trained" / time.strftime("%Y-%m-%d_%H-%M-%S")).resolve()
    if args.figure:
        print(f"wrote {figure(sweep, Path(args.figure), runs=args.runs)}")
        return
    if args.boot:
        boots = {name: boot(sweep, name, args.seeds.split(","), sources, {**os.environ, "WANDB_MODE": "offline"}, runs=args.runs) for name, sources in BOOTS}
        (sweep / "boot.json").write_text(json.dumps({"boot": boots}, indent=1) + "\n")
        print(f"wrote {sweep / 'boot.json'}")
        sys.exit(1 if any("error" in b for b in boots.values()) else 0)
    if args.compare:
        print(json.dumps(compare(sweep, runs=args.runs), indent=1))
        return
    sweep.mkdir(parents=True, exist_ok=True)
    seeds = args.seeds.split(",")
    env = {**os.environ, "WANDB_MODE": "offline", "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
    extra = [f"trainer.max_epochs={args.epochs}", *args.overrides]
    t0 = time.perf_counter()
    import threading

    codes = [0, 0]
    threads = [threading.Thread(target=lambda k=k, lane=lane: codes.__setitem__(k, run_lane(k, lane, sweep, args.seeds, extra, env)))
               for k, lane in enumerate(lanes(sweep))]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    minutes = (time.perf_counter() - t0) / 60
    print(f"lanes exited {codes} after {minutes:.1f} min", flush=True)
    env2 = {**os.environ, "WANDB_MODE": "offline"}
    boots = {name: boot(sweep, name, seeds, sources, env2) for name, sources in BOOTS}
    (sweep / "boot.json").write_text(json.dumps({"train_minutes": minutes, "boot": boots}, indent=1) + "\n")
    dirs = [sweep / name for lane in lanes(sweep) for name, _, _ in lane]
    report = [str(BIN / "depthbins-report"), *map(str, dirs), "--out", str(sweep), "--baseline", f"{CONT},trained_uncertainty=none"]
    print("$ " + shlex.join(report), flush=True)
    out = subprocess.run(report, env=env2, cwd=ROOT, capture_output=True, text=True)
    sys.stdout.write(out.stdout)
    sys.stderr.write(out.stderr[-3000:])
    if args.out:
        dest = Path(args.out)
        dest.mkdir(parents=True, exist_ok=True)
        for name in ("report.md", "report.csv", "boot.json"):
            if (sweep / name).is_file():
                shutil.copy(sweep / name, dest / f"trained_{name}")
    sys.exit(1 if any(codes) or out.returncode else 0)


if __name__ == "__main__":
    main()
