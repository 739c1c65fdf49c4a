"""Benchmark: one full training step at 416x128 (depth net on frame 0, pose net on (-1,0) and (0,+1),
warping and all losses at 4 scales, backward, Adam step) for the continuous head, ADDV-32 and
ADDV-128, next to Monodepth2.

Two Monodepth2 yardsticks:
- **the real one** — Monodepth2's own ``Trainer.process_batch`` + backward + Adam, run by
  ``../shared/monodepth2-bench/bench_monodepth2.py`` from a checkout at ``$MONODEPTH2_DIR`` (see its
  README; ``fetch github:nianticlabs/monodepth2`` gives the mirror). Timed in every round, in the
  same run as depthbins;
- **the restatement** (``md2-style``) — depthbins' networks with ``bench/monodepth2_ref.py``'s
  straightforward Monodepth2 losses (per-frame back-projection, per-scale identity loss, five-pool
  SSIM), for machines without a checkout. The table says how far it is from the real one.

A round runs every configuration once, its processes in an order rotated between rounds,
``--rounds`` (default 9, about 40 minutes; with 5 the bootstrap interval of a median reaches the
slowest round) rounds: this VM's speed drifts by ±10–40 % over minutes, so a ratio is
taken *within* a round (a row over its yardstick of the same round) and reported as the median over
rounds with a bootstrap 95 % interval (``bench/timing.py``); a target is met only when the whole
interval is under it, and "not resolved" when the interval straddles it. The load average is printed
before and after. Within a round the depthbins rows of one kind (eager, or ``+compile``) share one
process and their steps interleave: every row is built and warmed, then ``--steps`` passes run one
step of each row, the order rotated from pass to pass. So a step ratio between two heads is taken
between steps seconds apart, not between processes a minute apart (which let the machine's drift
into every ratio: 1.25 [1.22, 1.33] for an ADDV-128 that read 1.22 [1.21, 1.24] in one process,
``records/train_step_5rounds_md2_real_per_image.log``). Monodepth2 runs in its own process, and so
do rows whose setting is the whole process's (``*-untuned``, ``*-cached``, ``md2-style``). A
process's peak RSS is every row's in it at once, so the rows a memory ratio needs (continuous,
ADDV-128, the ``RSS_OTHERS``) also run in a process of their own each round (``--rss-steps`` steps):
the ``peak MiB`` and ``alone s`` columns.

The depthbins rows run as ``depthbins-train`` runs them (allocator tuned, :mod:`depthbins.app.perf`; channels-last networks, ``model.channels_last``);
and with the job's fused Adam (``model.optimizer.fused``); ``*-untuned``, ``*+nchw`` and
``*-unfused`` rows show what each of the three buys; ``*+compile`` rows run the photometric error
through ``torch.compile`` (``loss.compile=true``; compiled in the warm-up steps, not timed);
every row stages the backward by scale and image (``loss.staged_backward``, ``loss.stage_images=auto``,
per image at this size, :mod:`depthbins.losses.staged`) and keeps each probability volume until its stage; ``*-byscale``
rows stage by scale only, the whole batch at once (``loss.stage_images=0``); ``*-unstaged`` rows run
one backward over the step instead (and recompute ADDV-128's scale-0 volume, ``CACHE_BYTES``),
``addv-*-recomputed`` rows stage but recompute that volume (``loss.keep_volumes=false``);
``addv-*-cached`` rows (unstaged only) keep every volume (``discretization.volume.CACHE_BYTES``
unlimited). The
``vs cont.`` column divides a row's peak RSS by the continuous row's of the same kind (compiled or
not).

The ``nets-only`` row is the floor of any implementation of this step: the same depth and pose nets
(continuous head), channels-last, forward and backward and the fused Adam update, with a trivial
loss (the mean disparities plus the poses' sum) in place of the objective — the convolutions,
BatchNorms and activations that the paper's networks cost whatever the loss code does. Its ratio to
the real Monodepth2 step is the lowest ratio any loss implementation can reach on this machine.
Prints figures; asserts nothing.

    python bench/train_step.py [--batch 8] [--rounds 9] [--steps 4] [--rss-steps 2] [--configs ...]
    MONODEPTH2_DIR=/tmp/monodepth2 python bench/train_step.py
    python bench/train_step.py --pool records/RUN1.log records/RUN2.log   # the targets over both runs' rounds
"""

from __future__ import annotations

import argparse
import json
import os
import re
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

from timing import head_overrides, load_average, ratio_interval, rotated, verdict  # noqa: E402  (bench/, beside this file)
H, W = 128, 416
MD2_BENCH = Path(os.environ.get("MONODEPTH2_BENCH", ROOT.parent / "shared" / "monodepth2-bench" / "bench_monodepth2.py"))
#: The rows the targets are about (issue 23), run by ``make bench``; ``--configs`` adds the others
#: (md2-style, nets-only, continuous+nchw, addv-128+nchw, continuous-untuned, continuous-unfused,
#: addv-128-cached+compile).
DEFAULT_CONFIGS = ["md2-real", "continuous", "addv-32", "addv-128", "continuous+compile", "addv-32+compile", "addv-128+compile"]
#: (row, yardstick, target ratio): the step-time targets, judged per round.
TARGETS = [("addv-32", "continuous", 1.10), ("addv-128", "continuous", 1.25), ("addv-32+compile", "continuous+compile", 1.10),
           ("addv-128+compile", "continuous+compile", 1.25), ("continuous+compile", "md2-real", 0.60)]
RSS_TARGET = ("addv-128", "continuous", 1.05)
#: The ratios printed beside the targets' when their rows ran: the recomputed volume, the stages by
#: scale and the unstaged step (``addv-128-recomputed``: ``loss.keep_volumes=false``; ``*-byscale``:
#: ``loss.stage_images=0``; ``*-unstaged``: ``loss.staged_backward=false``).
STEP_OTHERS = [("addv-128-recomputed", "continuous", 1.25), ("addv-128-byscale", "continuous-byscale", 1.25),
               ("addv-128-unstaged", "continuous-unstaged", 1.25)]
RSS_OTHERS = [("addv-128-recomputed", "continuous", 1.05), ("addv-128-byscale", "continuous-byscale", 1.05),
              ("addv-128-unstaged", "continuous-unstaged", 1.05)]


def _rss_mib() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


#: Suffixes whose setting is the whole process's (the allocator, ``CACHE_BYTES``): such a row, and
#: ``md2-style`` (Monodepth2's plain allocator), never shares a process with another row.
SOLO_SUFFIXES = ("-untuned", "-cached")


def shares_process(config: str) -> bool:
    """Whether ``config`` may run in a shared process beside others of its kind (see :func:`groups`)."""
    name = config.removesuffix("+nchw").removesuffix("+compile")
    return config != "md2-real" and name != "md2-style" and not name.endswith(SOLO_SUFFIXES)


def groups(configs: list[str]) -> list[list[str]]:
    """The processes a round runs for ``configs``' step times: ``md2-real`` alone; the rows that may
    share one process, eager and compiled apart (``+compile``); every other row alone. So every
    step-time ratio between two rows of one kind is taken between steps of one process, seconds apart."""
    processes: dict = {}  # a shared process keyed by its kind (compiled or not), every other row by its name
    for c in configs:
        processes.setdefault(("+compile" in c) if shares_process(c) else c, []).append(c)
    return list(processes.values())


def build_step(config: str, batch: int, channels_last: bool):
    """``config``'s training step at ``batch`` x 416x128 (zero the gradients, forward, loss, backward,
    Adam; it returns the loss), the model built as ``depthbins-train`` builds the job's. Process-wide
    settings (``-untuned``, ``-cached``) are :func:`_prepare_process`'s."""
    config = config.removesuffix("+nchw")
    fused = not config.endswith("-unfused")
    compiled = config.endswith("+compile")
    config = config.removesuffix("+compile")
    staging = {"-unstaged": "loss.staged_backward=false", "-recomputed": "loss.keep_volumes=false", "-byscale": "loss.stage_images=0"}
    extra = [o for suffix, o in staging.items() if config.endswith(suffix)]
    config = config.removesuffix("-unstaged").removesuffix("-recomputed").removesuffix("-byscale")
    config = config.removesuffix("-untuned").removesuffix("-unfused").removesuffix("-cached")
    import torch

    from depthbins.stack import build_model
    from depthbins.geometry import DEFAULT_NORMALISED_K, scale_intrinsics

    torch.manual_seed(0)
    # the training job's model from conf/ (ADDV: τ 0.5, the config's defaults), as depthbins-train builds it
    model = build_model([*head_overrides(config), f"loss.compile={str(compiled).lower()}", f"model.channels_last={str(channels_last).lower()}",
                         *extra])
    # the job's optimiser (conf/model/default.yaml: fused Adam); the restatement keeps Monodepth2's plain Adam
    opt = torch.optim.Adam(model.parameters(), 1e-4, fused=fused and config != "md2-style")
    Ks, inv_Ks = scale_intrinsics(DEFAULT_NORMALISED_K, W, H, 4)
    K = [torch.from_numpy(k)[None].repeat(batch, 1, 1) for k in Ks]
    inv_K = [torch.from_numpy(k)[None].repeat(batch, 1, 1) for k in inv_Ks]
    frames = torch.rand(batch, 3, 3, H, W)
    target = [torch.nn.functional.interpolate(frames[:, 0], scale_factor=1 / 2**s, mode="area") if s else frames[:, 0] for s in range(4)]
    sources = [frames[:, 1:]]

    if config == "md2-style":
        from monodepth2_ref import monodepth2_losses  # bench/, beside this file

        colors = {(0, s): target[s] for s in range(4)}
        colors[(-1, 0)], colors[(1, 0)] = frames[:, 1], frames[:, 2]

        def step():
            heads = model.depth_net(frames[:, 0])
            Ts = {f: model.pose_net.relative_pose(frames[:, 0], colors[(f, 0)], f) for f in (-1, 1)}
            loss, _, _ = monodepth2_losses({s: o.disp for s, o in heads.items()}, colors, {0: K[0]}, {0: inv_K[0]}, Ts, [0, -1, 1], H, W)
            return loss
    elif config == "nets-only":

        def step():
            target_aug = frames[:, 0].contiguous(memory_format=torch.channels_last) if channels_last else frames[:, 0]
            heads = model.depth_net(target_aug)
            return sum(o.disp.mean() for o in heads.values()) + model.poses(target_aug, frames[:, 1:]).sum()
    else:

        def step():
            return model(target, sources, K, frames[:, 0], frames[:, 1:]).losses.loss

    def train_step() -> float:
        opt.zero_grad(set_to_none=True)
        loss = step()
        loss.backward()
        opt.step()
        return float(loss.detach())

    return train_step


def _prepare_process(configs: list[str]) -> None:
    """The process-wide settings of ``configs`` (all of one process): ``CACHE_BYTES`` unlimited for
    ``-cached``, the allocator tuned unless ``-untuned`` or ``md2-style``."""
    names = [c.removesuffix("+nchw").removesuffix("+compile") for c in configs]
    if any(n.endswith("-cached") for n in names):
        from depthbins.discretization import volume

        volume.CACHE_BYTES = float("inf")
    if not any(n.endswith("-untuned") or n == "md2-style" for n in names):
        from depthbins.app.perf import tune_allocator

        tune_allocator()


def run_one(config: str, batch: int, steps: int, channels_last: bool) -> dict:
    """One row in a process of its own: the median of ``steps`` steps after 2 warm-up, the process's
    peak RSS (its own: nothing else ran in it) and the last loss."""
    _prepare_process([config])
    train_step = build_step(config, batch, channels_last)
    base_rss = _rss_mib()
    times = []
    for i in range(steps + 2):
        t0 = time.perf_counter()
        loss = train_step()
        if i >= 2:
            times.append(time.perf_counter() - t0)
    return {"median_s": statistics.median(times), "peak_rss_mib": _rss_mib(), "peak_over_model_mib": _rss_mib() - base_rss, "loss": loss}


def run_group(configs: list[str], batch: int, steps: int, round_index: int) -> dict[str, dict]:
    """Rows of one kind in one process, their steps interleaved: every row is built and warmed (2
    steps each, which compiles the ``+compile`` rows), then ``steps`` passes run one step of each row,
    in an order rotated from pass to pass (and from round to round by ``round_index``). Returns each row's median step, its steps and its last loss; no peak
    RSS (the process's is every row's at once: :func:`run_one` measures it)."""
    _prepare_process(configs)
    trains = {c: build_step(c, batch, _channels_last(c)) for c in configs}
    for c in trains:
        trains[c]()
        trains[c]()
    times: dict[str, list[float]] = {c: [] for c in trains}
    losses: dict[str, float] = {}
    for i in range(steps):
        for c in rotated(list(trains), round_index + i):
            t0 = time.perf_counter()
            losses[c] = trains[c]()
            times[c].append(time.perf_counter() - t0)
    return {c: {"median_s": statistics.median(t), "times": t, "loss": losses[c]} for c, t in times.items()}


def run_real_monodepth2(batch: int, steps: int) -> dict | None:
    if not os.environ.get("MONODEPTH2_DIR") or not MD2_BENCH.is_file():
        return None
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "md2.json"
        p = subprocess.run([sys.executable, str(MD2_BENCH), "--batch-sizes", str(batch), "--steps", str(steps), "--warmup", "2", "--skip-data", "--json", str(out)],
                           capture_output=True, text=True)
        if p.returncode or not out.is_file():
            print(p.stdout[-1500:], p.stderr[-1500:], file=sys.stderr)
            return None
        (r,) = json.loads(out.read_text())
    return {"median_s": r["step_s"]["median"], "peak_rss_mib": r["peak_rss_mib"]}


def _subprocess_json(args: list[str]):
    out = subprocess.run([sys.executable, __file__, *args], capture_output=True, text=True, cwd=ROOT)
    if out.returncode:
        print(out.stderr[-2000:], file=sys.stderr)
        return None
    return json.loads(out.stdout.strip().splitlines()[-1])


def _channels_last(config: str) -> bool:
    return not config.endswith("+nchw") and config.removesuffix("+compile") != "md2-style"


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--steps", type=int, default=4, help="timed steps of every row in a round (after 2 warm-up)")
    ap.add_argument("--rss-steps", type=int, default=2, help="timed steps of a row's process of its own, for its peak RSS")
    ap.add_argument("--rounds", type=int, default=9, help="9: with 5 the bootstrap interval of a median reaches the slowest round")
    ap.add_argument("--batch", type=int, nargs="+", default=[8])
    ap.add_argument("--configs", nargs="+", default=DEFAULT_CONFIGS)
    ap.add_argument("--one", nargs=3, metavar=("CONFIG", "BATCH", "CL"), help=argparse.SUPPRESS)
    ap.add_argument("--group", nargs="+", metavar="BATCH ROUND CONFIG", help=argparse.SUPPRESS)
    ap.add_argument("--pool", nargs="+", metavar="LOG", help="print the targets over the rounds of these logs of earlier runs, pooled; run nothing")
    args = ap.parse_args()
    if args.pool:
        pool_logs(args.pool)
        return
    if args.one or args.group:
        import torch

        torch.set_num_threads(int(os.environ.get("BENCH_THREADS", os.cpu_count() or 1)))
    if args.one:
        print(json.dumps(run_one(args.one[0], int(args.one[1]), args.steps, args.one[2] == "1")))
        return
    if args.group:
        batch, round_index, rows = int(args.group[0]), int(args.group[1]), args.group[2:]
        print(json.dumps(run_group(rows, batch, args.steps, round_index)))
        return
    configs = list(args.configs)
    if "md2-real" in configs and run_real_monodepth2(args.batch[0], 1) is None:
        print("(no real Monodepth2: set MONODEPTH2_DIR to a checkout, see ../shared/monodepth2-bench/README.md)")
        configs.remove("md2-real")
    # a row that shares its timing process gets a process of its own for its peak RSS when a memory ratio needs it
    rss_rows = [c for c in dict.fromkeys(x for t in [RSS_TARGET, *RSS_OTHERS] for x in t[:2]) if c in configs and shares_process(c)]
    units = [("steps", g) for g in groups(configs)] + [("rss", [c]) for c in rss_rows]
    results: dict[tuple[str, int], list[dict]] = {}
    per_round: dict[tuple[str, int, int], dict] = {}
    print(f"load average before: {load_average()}", flush=True)
    print("processes a round: " + "; ".join(f"{kind} {' '.join(rows)}" for kind, rows in units), flush=True)
    for batch in args.batch:
        for r in range(args.rounds):
            print(f"round {r + 1} of {args.rounds}, B={batch}, {time.strftime('%H:%M:%S')}, load {load_average()}", flush=True)
            for kind, rows in rotated(units, r):
                if rows == ["md2-real"]:
                    res = run_real_monodepth2(batch, args.steps)
                    got = {"md2-real": res} if res else {}
                elif kind == "rss" or len(rows) == 1:
                    steps = args.rss_steps if kind == "rss" else args.steps
                    res = _subprocess_json(["--steps", str(steps), "--one", rows[0], str(batch), "1" if _channels_last(rows[0]) else "0"])
                    got = {rows[0]: res} if res else {}
                else:
                    got = _subprocess_json(["--steps", str(args.steps), "--group", str(batch), str(r), *rows]) or {}
                for config, res in got.items():
                    entry = per_round.setdefault((config, batch, r), {})
                    if kind == "rss":
                        entry["peak_rss_mib"], entry["alone_s"] = res["peak_rss_mib"], res["median_s"]
                        print(round_line(r + 1, config, batch, "alone", res["median_s"], res["peak_rss_mib"]), flush=True)
                    else:
                        entry.update(res)
                        if len(rows) == 1:
                            entry["alone_s"] = res["median_s"]
                        where = "alone" if len(rows) == 1 else f"shared by {len(rows)}"
                        print(round_line(r + 1, config, batch, where, res["median_s"], res.get("peak_rss_mib")), flush=True)
    for (config, batch, r), entry in per_round.items():
        results.setdefault((config, batch), []).append(entry)
    print(f"\nTraining step, {W}x{H}, frames 0/-1/+1, 4 scales, ResNet-18 from scratch, Adam; median over {args.rounds} rounds "
          f"(each the median of {args.steps} steps after 2 warm-up, the rows of one kind interleaved step by step in one process; "
          f"'alone': the median of {args.rss_steps} steps in a process of the row's own, which gives its peak RSS); "
          f"load average now {os.getloadavg()[0]:.2f}")
    print(f"{'config':<20} {'B':>2} {'step s':>8} {'spread':>13} {'vs md2':>7} {'vs md2-style':>12} {'alone s':>8} {'peak MiB':>9} {'vs cont.':>8}")

    def med(key, config, batch):
        vals = [x[key] for x in results.get((config, batch), []) if key in x]
        return statistics.median(vals) if vals else None

    for (config, batch), runs in results.items():
        times = [x["median_s"] for x in runs if "median_s" in x]
        if not times:
            continue
        step = med("median_s", config, batch)
        real, style = med("median_s", "md2-real", batch), med("median_s", "md2-style", batch)
        own_rss = med("peak_rss_mib", config, batch)
        cont = med("peak_rss_mib", "continuous+compile" if config.endswith("+compile") else "continuous", batch)
        alone = med("alone_s", config, batch)
        vs_real = f"{step / real:.2f}x" if real else "-"
        vs_style = f"{step / style:.2f}x" if style else "-"
        vs_cont = f"{own_rss / cont:.2f}x" if cont and own_rss else "-"
        spread = f"{min(times):.2f}-{max(times):.2f}"
        alone_text = f"{alone:.3f}" if alone else "-"
        rss_text = f"{own_rss:.0f}" if own_rss else "-"
        print(f"{config:<20} {batch:>2} {step:>8.3f} {spread:>13} {vs_real:>7} {vs_style:>12} {alone_text:>8} {rss_text:>9} {vs_cont:>8}")
    print(f"load average after: {load_average()}")
    report_targets(per_round, args.batch, range(args.rounds), results)

def report_targets(per_round: dict, batches: list[int], rounds, present: dict | None = None) -> None:
    """Print every target's per-round ratio: median [bootstrap 95 % interval] and verdict.
    ``per_round[(config, batch, round)]``: that round's ``median_s`` (its step time in its timing
    process), ``alone_s`` and ``peak_rss_mib`` (its process of its own); ``rounds``: the round keys;
    the ``STEP_OTHERS`` and ``RSS_OTHERS`` are printed when their row is in ``present``
    (``(config, batch)`` keys) or, without it, has rounds in ``per_round``."""
    present = present if present is not None else {(c, b) for c, b, _ in per_round}
    print("\nTargets (per-round ratios: median [bootstrap 95 % interval] over the rounds that ran both rows):")
    for batch in batches:
        targets = [(*t, "median_s", True) for t in TARGETS] + [(*RSS_TARGET, "peak_rss_mib", True)]
        others = [(*t, "median_s", False) for t in STEP_OTHERS] + [(*t, "peak_rss_mib", False) for t in RSS_OTHERS]
        for row, base, target, key, always in targets + others:
            if not always and (row, batch) not in present:
                continue
            ratios = [per_round[row, batch, r][key] / per_round[base, batch, r][key] for r in rounds
                      if key in per_round.get((row, batch, r), {}) and key in per_round.get((base, batch, r), {})]
            what = "peak RSS" if key == "peak_rss_mib" else "step"
            if not ratios:
                print(f"  {row} {what} / {base} (B={batch}): not measured")
                continue
            m, lo, hi = ratio_interval(ratios)
            print(f"  {row:<18} {what:<8} / {base:<18} B={batch}: {m:.3f}x [{lo:.3f}, {hi:.3f}] over {len(ratios)} rounds; "
                  f"target <= {target}x: {verdict(lo, hi, target)}")


def round_line(r: int, config: str, batch: int, where: str, step_s: float, rss_mib: float | None = None) -> str:
    """One row's line of round ``r`` in the log (``where``: ``alone`` or ``shared by K``), the form
    :func:`parse_rounds` reads back."""
    rss = f"  peak RSS {rss_mib:.0f} MiB" if rss_mib is not None else ""
    return f"  round {r}  {config:<20} B={batch}  {where}: step {step_s:.3f} s{rss}"


_ROUND_LINE = re.compile(r"^  round (\d+)  (\S+)\s+B=(\d+)  (alone|shared by \d+): step ([0-9.]+) s(?:  peak RSS ([0-9.]+) MiB)?$")


def parse_rounds(log: str, tag: int = 0) -> dict[tuple[str, int, tuple[int, int]], dict]:
    """The per-round entries of :func:`report_targets` from a log of this bench's default run (the
    ``round R  CONFIG  B=…`` lines of :func:`round_line`), the rounds keyed ``(tag, R)`` so that several logs pool. An
    ``alone`` line is the step of a row that never shares a process (:func:`shares_process`), else
    the memory run of a row that does."""
    per_round: dict = {}
    for line in log.splitlines():
        m = _ROUND_LINE.match(line)
        if not m:
            continue
        r, config, batch, where, step, rss = m.groups()
        entry = per_round.setdefault((config, int(batch), (tag, int(r))), {})
        if where != "alone":
            entry["median_s"] = float(step)
            continue
        entry["alone_s"] = float(step)
        if not shares_process(config):
            entry["median_s"] = float(step)
        if rss is not None:
            entry["peak_rss_mib"] = float(rss)
    return per_round


def pool_logs(paths: list[str]) -> None:
    """``--pool LOG…``: the targets over the rounds of several runs' logs at once (runs of the same
    code: each round's ratio is still taken within the round, and the bootstrap resamples rounds)."""
    per_round: dict = {}
    for tag, path in enumerate(paths):
        found = parse_rounds(Path(path).read_text(), tag)
        if not found:
            raise SystemExit(f"{path}: no 'round R  CONFIG  B=...' lines (not a log of bench/train_step.py)")
        rounds = {r for _, _, r in found}
        print(f"{path}: {len(rounds)} rounds, rows {' '.join(sorted({c for c, _, _ in found}))}")
        per_round.update(found)
    batches = sorted({b for _, b, _ in per_round})
    report_targets(per_round, batches, sorted({r for _, _, r in per_round}))


if __name__ == "__main__":
    main()
