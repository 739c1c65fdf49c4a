"""Benchmark: how many images a stage of the staged step (``accel.staging``) should hold, timed in
one process so that the sizes compare on the same model, batch and allocator.

    python bench/stage_size.py --head addv --bins 32 --height 96 --width 320 --batch 8 --sizes 1,2,4,8,0

One model of this checkout's training config (as ``bench/step_worker.py`` builds it) on random
frames; each repetition times one training step per stage size (0 = ``accel.staging=off``), the
sizes' order rotated from repetition to repetition. Prints, per size, the median step and the
median of its per-repetition ratios to the first size with their 20–80 % range. It times the
stage size alone: ``bench/train_step.py`` times the defaults against earlier commits and reports
the peak RSS, which one process cannot tell apart per size. Prints figures; asserts nothing.
"""

from __future__ import annotations

import argparse
import statistics
import time


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--head", default="addv")
    ap.add_argument("--bins", type=int, default=32)
    ap.add_argument("--height", type=int, default=96)
    ap.add_argument("--width", type=int, default=320)
    ap.add_argument("--batch", type=int, default=8)
    ap.add_argument("--sizes", default="1,4,0", help="images a stage, comma-separated; 0 = one backward over the step")
    ap.add_argument("--reps", type=int, default=12)
    args = ap.parse_args()

    from depthbins.app.perf import tune_allocator

    tune_allocator()
    import hydra
    import torch
    import torch.nn.functional as F
    from hydra import compose, initialize_config_dir

    import depthbins.staging as staging
    from depthbins.cli._hydra import CONFIG_DIR
    from depthbins.geometry import DEFAULT_NORMALISED_K, scale_intrinsics

    B, H, W = args.batch, args.height, args.width
    overrides = [f"discretization={args.head}", f"bins={args.bins}", f"data.height={H}", f"data.width={W}", f"data.batch_size={B}"]
    with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base=None):
        cfg = compose(config_name="train", overrides=overrides)
    torch.manual_seed(0)
    module = hydra.utils.instantiate(cfg.model)
    model = module.model.train()
    optimizer = module.optimizer_factory(model.parameters())
    Ks, _ = scale_intrinsics(DEFAULT_NORMALISED_K, W, H, 4)
    K = [torch.from_numpy(k)[None].repeat(B, 1, 1).float() for k in Ks]
    frames = torch.rand(B, 3, 3, H, W)
    target = [frames[:, 0]] + [F.interpolate(frames[:, 0], scale_factor=1 / 2**s, mode="area") for s in range(1, 4)]
    sizes = [int(v) for v in args.sizes.split(",")]
    chosen = [sizes[0]]
    staging.images_per_stage = lambda *_: chosen[0]  # the size under test, whatever auto would choose

    def step(size: int) -> float:
        chosen[0], model.staging = size, ("auto" if size else "off")
        t0 = time.perf_counter()
        optimizer.zero_grad(set_to_none=True)
        model(target, [frames[:, 1:]], K, frames[:, 0], frames[:, 1:]).losses.loss.backward()
        optimizer.step()
        return time.perf_counter() - t0

    for size in sizes:  # warm-up
        step(size)
    times: dict[int, list[float]] = {size: [] for size in sizes}
    for r in range(args.reps):
        for size in sizes[r % len(sizes):] + sizes[: r % len(sizes)]:
            times[size].append(step(size))
    name = f"{args.head}-{args.bins}" if args.head != "continuous" else "continuous"
    for size in sizes:
        ratios = sorted(a / b for a, b in zip(times[size], times[sizes[0]]))
        low, high = ratios[len(ratios) // 5], ratios[-1 - len(ratios) // 5]
        print(f"{name} {H}x{W}x{B} images a stage {size or 'off'}: step {statistics.median(times[size]):.3f} s, "
              f"/ {sizes[0] or 'off'}: {statistics.median(ratios):.3f} [{low:.3f}, {high:.3f}]", flush=True)


if __name__ == "__main__":
    main()
