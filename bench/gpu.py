"""Benchmark on a GPU: training-step time, samples/s and peak CUDA memory for the continuous head,
ADDV-32 and ADDV-128 at 416x128, B=12, in float32 and bf16-mixed, NCHW and channels_last (and
torch.compile of the encoders with --compile) on one card.

Under bf16-mixed the heads, the pose transforms and the objective run in float32
(depthbins.precision); each row also gives the loss relative to the float32 row of its config, so a
precision problem shows. Every configuration runs in this process, one after another, with the
CUDA memory statistics reset between them.

    python bench/gpu.py                                  # on a CUDA machine
    python bench/gpu.py --device cpu --batch 1 --size 64x192 --steps 1 --warmup 0   # the CPU smoke run the tests use
Prints a table; --json writes the rows. Asserts nothing.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from pathlib import Path


CONFIGS = ["continuous", "addv-32", "addv-128"]


def build(config: str, device, channels_last: bool, compile_trunk: bool):
    import torch

    from depthbins.stack import build_model
    from timing import head_overrides  # bench/, beside this file

    torch.manual_seed(0)
    model = build_model([*head_overrides(config), f"model.channels_last={str(channels_last).lower()}"]).to(device)
    if compile_trunk:
        model.depth_net.encoder.compile()
        model.pose_net.encoder.compile()
    return model


def run(config: str, precision: str, channels_last: bool, compile_trunk: bool, device: str, batch: int, H: int, W: int, steps: int, warmup: int) -> dict:
    import torch

    from depthbins.geometry import DEFAULT_NORMALISED_K, scale_intrinsics

    dev = torch.device(device)
    model = build(config, dev, channels_last, compile_trunk)
    opt = torch.optim.Adam(model.parameters(), 1e-4, fused=True)  # the job's (accel.fused_adam)
    Ks, _ = scale_intrinsics(DEFAULT_NORMALISED_K, W, H, 4)
    K = [torch.from_numpy(k)[None].repeat(batch, 1, 1).to(dev) for k in Ks]
    gen = torch.Generator(device="cpu").manual_seed(1)
    frames = torch.rand(batch, 3, 3, H, W, generator=gen).to(dev)
    target = [torch.nn.functional.interpolate(frames[:, 0], scale_factor=1 / 2**s, mode="area") if s else frames[:, 0] for s in range(4)]
    amp = precision == "bf16-mixed"

    def step():
        opt.zero_grad(set_to_none=True)
        with torch.autocast(device_type=dev.type, dtype=torch.bfloat16, enabled=amp):
            loss = model(target, [frames[:, 1:]], K, frames[:, 0], frames[:, 1:]).losses.loss
        loss.backward()
        opt.step()
        return float(loss.detach())

    def sync():
        if dev.type == "cuda":
            torch.cuda.synchronize()

    if dev.type == "cuda":
        torch.cuda.empty_cache()
        torch.cuda.reset_peak_memory_stats()
    first_loss = None
    for i in range(warmup):
        loss = step()
        first_loss = first_loss if first_loss is not None else loss
    sync()
    times = []
    for _ in range(steps):
        t0 = time.perf_counter()
        loss = step()
        sync()
        times.append(time.perf_counter() - t0)
        first_loss = first_loss if first_loss is not None else loss
    med = statistics.median(times)
    peak = torch.cuda.max_memory_allocated() / 2**20 if dev.type == "cuda" else None
    del model, opt
    return {"config": config, "precision": precision, "channels_last": channels_last, "compile": compile_trunk, "batch": batch,
            "step_s": med, "samples_per_s": batch / med, "peak_cuda_mib": peak, "first_loss": first_loss}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--device", default="cuda")
    ap.add_argument("--batch", type=int, default=12)
    ap.add_argument("--size", default="128x416", help="HxW")
    ap.add_argument("--steps", type=int, default=20)
    ap.add_argument("--warmup", type=int, default=5)
    ap.add_argument("--configs", nargs="+", default=CONFIGS)
    ap.add_argument("--precisions", nargs="+", default=["32-true", "bf16-mixed"])
    ap.add_argument("--layouts", nargs="+", default=["nchw", "channels_last"])
    ap.add_argument("--compile", action="store_true", help="also rows with torch.compile of the encoders")
    ap.add_argument("--json", default=None)
    args = ap.parse_args()
    import torch

    if args.device.startswith("cuda") and not torch.cuda.is_available():
        sys.exit("bench/gpu.py: no CUDA device here (use --device cpu for a smoke run)")
    if args.device.startswith("cuda"):
        torch.backends.cudnn.benchmark = True
        print(f"{torch.cuda.get_device_name()}, torch {torch.__version__}, CUDA {torch.version.cuda}")
    H, W = (int(v) for v in args.size.split("x"))
    rows = []
    for config in args.configs:
        for precision in args.precisions:
            for layout in args.layouts:
                for compiled in ([False, True] if args.compile else [False]):
                    r = run(config, precision, layout == "channels_last", compiled, args.device, args.batch, H, W, args.steps, args.warmup)
                    rows.append(r)
                    print(f"  {config:<11} {precision:<10} {layout:<13} {'compiled' if compiled else '':<8} {r['step_s'] * 1e3:8.1f} ms  "
                          f"{r['samples_per_s']:7.1f} samples/s  peak {r['peak_cuda_mib'] or 0:7.0f} MiB", flush=True)
    base = {r["precision"]: r for r in rows if r["config"] == "continuous" and not r["channels_last"] and not r["compile"]}
    print(f"\nTraining step, {W}x{H}, B={args.batch}, frames 0/-1/+1, 4 scales, ResNet-18, Adam; median of {args.steps} steps after {args.warmup} warm-up, {args.device}")
    print(f"{'config':<11} {'precision':<10} {'layout':<13} {'compile':<8} {'step ms':>8} {'samples/s':>10} {'vs continuous':>13} {'peak MiB':>9} {'loss vs fp32':>12}")
    for r in rows:
        ref = base.get(r["precision"]) or base.get("32-true")
        fp32 = next((q for q in rows if q["config"] == r["config"] and q["precision"] == "32-true" and q["channels_last"] == r["channels_last"] and q["compile"] == r["compile"]), None)
        rel = f"{abs(r['first_loss'] - fp32['first_loss']) / abs(fp32['first_loss']):.1e}" if fp32 and fp32 is not r else "-"
        vs = f"{r['step_s'] / ref['step_s']:.2f}x" if ref else "-"  # against the continuous NCHW row of its precision
        peak = f"{r['peak_cuda_mib']:.0f}" if r["peak_cuda_mib"] is not None else "-"
        print(f"{r['config']:<11} {r['precision']:<10} {'channels_last' if r['channels_last'] else 'nchw':<13} {'yes' if r['compile'] else '':<8} "
              f"{r['step_s'] * 1e3:>8.1f} {r['samples_per_s']:>10.1f} {vs:>13} {peak:>9} {rel:>12}")
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=1))


if __name__ == "__main__":
    main()
