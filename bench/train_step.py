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

Each configuration runs in its own process (its peak RSS is its own), once per round in a rotated
order, ``--rounds`` (default 5) rounds: this VM's speed drifts by ±10–40 % over minutes, so a ratio
is taken *within* a round (a row over its yardstick of the same round) and reported as the median
over rounds with a bootstrap 95 % interval (``bench/timing.py``); a target is met only when the whole
interval is under it, and "not resolved" when the interval straddles it. The load average is printed
before and after. depthbins rows run as ``depthbins-train``
runs them (allocator tuned, :mod:`depthbins.app.perf`; channels-last networks, ``model.channels_last``);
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

    python bench/train_step.py [--batch 8] [--rounds 5] [--steps 4] [--configs ...]
    MONODEPTH2_DIR=/tmp/monodepth2 python bench/train_step.py
"""

from __future__ import annotations

import argparse
import json
import os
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


def run_one(config: str, batch: int, steps: int, channels_last: bool) -> dict:
    tuned = not config.endswith("-untuned")
    fused = not config.endswith("-unfused")
    compiled = config.endswith("+compile")
    config = config.removesuffix("+compile")
    cached = config.endswith("-cached")
    staging = {"-unstaged": "loss.staged_backward=false", "-recomputed": "loss.keep_volumes=false", "-byscale": "loss.stage_images=0"}
    extra = [o for suffix, o in staging.items() if config.endswith(suffix)]
    config = config.removesuffix("-unstaged").removesuffix("-recomputed").removesuffix("-byscale")
    config = config.removesuffix("-untuned").removesuffix("-unfused").removesuffix("-cached")
    if cached:
        from depthbins.discretization import volume

        volume.CACHE_BYTES = float("inf")
    if tuned and config != "md2-style":
        from depthbins.app.perf import tune_allocator

        tune_allocator()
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

    base_rss = _rss_mib()
    times = []
    for i in range(steps + 2):
        t0 = time.perf_counter()
        opt.zero_grad(set_to_none=True)
        loss = step()
        loss.backward()
        opt.step()
        if i >= 2:
            times.append(time.perf_counter() - t0)
    return {"median_s": statistics.median(times), "peak_rss_mib": _rss_mib(), "peak_over_model_mib": _rss_mib() - base_rss, "loss": float(loss)}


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


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--steps", type=int, default=4)
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--batch", type=int, nargs="+", default=[8])
    ap.add_argument("--configs", nargs="+", default=DEFAULT_CONFIGS)
    ap.add_argument("--one", nargs=3, metavar=("CONFIG", "BATCH", "CL"), help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.one:
        import torch

        torch.set_num_threads(int(os.environ.get("BENCH_THREADS", os.cpu_count() or 1)))
        print(json.dumps(run_one(args.one[0], int(args.one[1]), args.steps, args.one[2] == "1")))
        return
    configs = list(args.configs)
    if "md2-real" in configs and run_real_monodepth2(args.batch[0], 1) is None:
        print("(no real Monodepth2: set MONODEPTH2_DIR to a checkout, see ../shared/monodepth2-bench/README.md)")
        configs.remove("md2-real")
    results: dict[tuple[str, int], list[dict]] = {}
    per_round: dict[tuple[str, int, int], dict] = {}
    print(f"load average before: {load_average()}", flush=True)
    for batch in args.batch:
        for r in range(args.rounds):
            for config in rotated(configs, r):
                if config == "md2-real":
                    res = run_real_monodepth2(batch, args.steps)
                else:
                    name, cl = config.removesuffix("+nchw"), not config.endswith("+nchw") and config != "md2-style"
                    out = subprocess.run([sys.executable, __file__, "--steps", str(args.steps), "--one", name, str(batch), "1" if cl else "0"], capture_output=True, text=True, cwd=ROOT)
                    res = json.loads(out.stdout.strip().splitlines()[-1]) if out.returncode == 0 else None
                    if res is None:
                        print(out.stderr[-2000:], file=sys.stderr)
                if res is not None:
                    results.setdefault((config, batch), []).append(res)
                    per_round[config, batch, r] = res
                    print(f"  round {r + 1}  {config:<20} B={batch}  step {res['median_s']:.3f} s  peak RSS {res['peak_rss_mib']:.0f} MiB", flush=True)
    print(f"\nTraining step, {W}x{H}, frames 0/-1/+1, 4 scales, ResNet-18 from scratch, Adam; median over {args.rounds} rounds "
          f"(each the median of {args.steps} steps after 2 warm-up); load average now {os.getloadavg()[0]:.2f}")
    print(f"{'config':<20} {'B':>2} {'step s':>8} {'spread':>13} {'vs md2':>7} {'vs md2-style':>12} {'peak MiB':>9} {'vs cont.':>8}")
    med = {k: statistics.median(x["median_s"] for x in v) for k, v in results.items()}
    rss = {k: statistics.median(x["peak_rss_mib"] for x in v) for k, v in results.items()}
    for (config, batch), runs in results.items():
        times = [x["median_s"] for x in runs]
        real, style = med.get(("md2-real", batch)), med.get(("md2-style", batch))
        cont = rss.get(("continuous+compile" if config.endswith("+compile") else "continuous", batch))
        vs_real = f"{med[config, batch] / real:.2f}x" if real else "-"
        vs_style = f"{med[config, batch] / style:.2f}x" if style else "-"
        vs_cont = f"{rss[config, batch] / cont:.2f}x" if cont else "-"
        spread = f"{min(times):.2f}-{max(times):.2f}"
        print(f"{config:<20} {batch:>2} {med[config, batch]:>8.3f} {spread:>13} {vs_real:>7} {vs_style:>12} {rss[config, batch]:>9.0f} {vs_cont:>8}")
    print(f"load average after: {load_average()}")
    print("\nTargets (per-round ratios: median [bootstrap 95 % interval] over the rounds that ran both rows):")
    for batch in args.batch:
        targets = [(*t, "median_s", True) for t in TARGETS] + [(*RSS_TARGET, "peak_rss_mib", True)]
        others = [(*t, "median_s", False) for t in STEP_OTHERS] + [(*t, "peak_rss_mib", False) for t in RSS_OTHERS]
        for row, base, target, key, always in targets + others:
            if not always and (row, batch) not in results:
                continue
            ratios = [per_round[row, batch, r][key] / per_round[base, batch, r][key] for r in range(args.rounds)
                      if (row, batch, r) in per_round and (base, batch, r) in per_round]
            what = "peak RSS" if key == "peak_rss_mib" else "step"
            if not ratios:
                print(f"  {row} {what} / {base} (B={batch}): not measured")
                continue
            m, lo, hi = ratio_interval(ratios)
            print(f"  {row:<18} {what:<8} / {base:<18} B={batch}: {m:.3f}x [{lo:.3f}, {hi:.3f}] over {len(ratios)} rounds; "
                  f"target <= {target}x: {verdict(lo, hi, target)}")


if __name__ == "__main__":
    main()
