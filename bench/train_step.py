"""Benchmark: one full training step at 416x128 (depth net on frame 0, pose net on (-1,0) and (0,+1),
warping and all losses at 4 scales, backward, Adam step), for the continuous head, ADDV-32 and
ADDV-128 at B=4 and 8, plus a Monodepth2-style step (same networks; Monodepth2's per-frame
back-projection, per-scale identity loss and five-pool SSIM) for a same-machine ratio.

Each configuration runs in its own process so its peak resident memory is its own.
Prints figures; asserts nothing.   Usage: python bench/train_step.py [--steps N] [--batch 4 8]
"""

from __future__ import annotations

import argparse
import functools
import json
import os
import resource
import statistics
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
H, W = 128, 416


def _rss_mib() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def run_one(config: str, batch: int, steps: int, channels_last: bool) -> dict:
    import torch

    from depthbins.discretization import AdaptiveBinsHead, ContinuousHead
    from depthbins.geometry import DEFAULT_NORMALISED_K, scale_intrinsics
    from depthbins.losses import SelfSupervisedObjective
    from depthbins.model import DepthPoseModel
    from depthbins.networks import DepthNet, PoseNet

    torch.manual_seed(0)
    if config in ("continuous", "monodepth2"):
        head = ContinuousHead
    else:
        head = functools.partial(AdaptiveBinsHead, num_bins=int(config.split("-")[1]), temperature=0.5)
    model = DepthPoseModel(DepthNet(head, pretrained=False), PoseNet(pretrained=False), SelfSupervisedObjective())
    if channels_last:
        model = model.to(memory_format=torch.channels_last)
    opt = torch.optim.Adam(model.parameters(), 1e-4)
    Ks, inv_Ks = scale_intrinsics(DEFAULT_NORMALISED_K, W, H, 4)
    K = [torch.from_numpy(k)[None].repeat(batch, 1, 1) for k in Ks]
    inv_K = [torch.from_numpy(k)[None].repeat(batch, 1, 1) for k in inv_Ks]
    frames = torch.rand(batch, 3, 3, H, W)
    target = [torch.nn.functional.interpolate(frames[:, 0], scale_factor=1 / 2**s, mode="area") if s else frames[:, 0] for s in range(4)]
    sources = [frames[:, 1:]]

    if config == "monodepth2":
        from tests.reference.monodepth2_ref import monodepth2_losses

        colors = {(0, s): target[s] for s in range(4)}
        colors[(-1, 0)], colors[(1, 0)] = frames[:, 1], frames[:, 2]

        def step():
            heads = model.depth_net(frames[:, 0])
            Ts = {f: model.pose_net.relative_pose(frames[:, 0], colors[(f, 0)], f) for f in (-1, 1)}
            loss, _, _ = monodepth2_losses({s: o.disp for s, o in heads.items()}, colors, {0: K[0]}, {0: inv_K[0]}, Ts, [0, -1, 1], H, W)
            return loss
    else:

        def step():
            x0, xs = frames[:, 0], frames[:, 1:]
            if channels_last:
                x0 = x0.contiguous(memory_format=torch.channels_last)
            return model(target, sources, K, x0, xs).losses.loss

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
    return {
        "config": config + ("+cl" if channels_last else ""),
        "batch": batch,
        "median_s": statistics.median(times),
        "peak_rss_mib": _rss_mib(),
        "peak_over_model_mib": _rss_mib() - base_rss,
    }


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--steps", type=int, default=5)
    ap.add_argument("--batch", type=int, nargs="+", default=[4, 8])
    ap.add_argument("--configs", nargs="+", default=["monodepth2", "continuous", "addv-32", "addv-128"])
    ap.add_argument("--channels-last", action="store_true", help="also run the channels_last variants")
    ap.add_argument("--one", nargs=3, metavar=("CONFIG", "BATCH", "CL"), help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.one:
        import torch

        torch.set_num_threads(int(os.environ.get("BENCH_THREADS", os.cpu_count() or 1)))
        print(json.dumps(run_one(args.one[0], int(args.one[1]), args.steps, args.one[2] == "1")))
        return
    rows = []
    variants = [False, True] if args.channels_last else [False]
    for batch in args.batch:
        for config in args.configs:
            for cl in variants:
                if cl and config == "monodepth2":
                    continue
                out = subprocess.run([sys.executable, __file__, "--steps", str(args.steps), "--one", config, str(batch), "1" if cl else "0"], capture_output=True, text=True, cwd=ROOT)
                if out.returncode:
                    print(out.stderr[-2000:], file=sys.stderr)
                    continue
                rows.append(json.loads(out.stdout.strip().splitlines()[-1]))
                r = rows[-1]
                print(f"  {r['config']:<16} B={r['batch']}  step {r['median_s']:.3f} s   peak RSS {r['peak_rss_mib']:.0f} MiB (+{r['peak_over_model_mib']:.0f} over model)", flush=True)
    print("\nTraining step, 416x128, frames 0/-1/+1, 4 scales, ResNet-18, Adam (median of %d steps)" % args.steps)
    print(f"{'config':<16} {'B':>2} {'step s':>8} {'vs md2':>7} {'peak MiB':>9} {'vs cont.':>8}")
    for r in rows:
        md2 = next((q for q in rows if q["config"] == "monodepth2" and q["batch"] == r["batch"]), None)
        cont = next((q for q in rows if q["config"] == "continuous" and q["batch"] == r["batch"]), None)
        ratio = f"{r['median_s'] / md2['median_s']:.2f}x" if md2 else "-"
        mem = f"{r['peak_rss_mib'] / cont['peak_rss_mib']:.2f}x" if cont else "-"
        print(f"{r['config']:<16} {r['batch']:>2} {r['median_s']:>8.3f} {ratio:>7} {r['peak_rss_mib']:>9.0f} {mem:>8}")


if __name__ == "__main__":
    main()
