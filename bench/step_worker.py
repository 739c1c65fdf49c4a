"""One row of ``bench/train_step.py`` in a process of its own: the training step of whatever
depthbins is first on the path (this checkout, or a worktree of an earlier commit through
``PYTHONPATH``), built from that checkout's own ``conf/`` as ``depthbins-train`` builds it — its
heads, its loss and its execution defaults — on random frames of the row's shape.

    python bench/step_worker.py --head addv --bins 32 --height 96 --width 320 --batch 8 --steps 3

Prints one JSON line: ``{"step_s": [...], "rss_mib": ..., "rss_now_mib": [...], "src": ...}`` (each
step's seconds after the warm-up steps, the process's peak resident set, and the resident set after
each of those steps, which tells a heap that keeps growing from one that has settled). Only APIs every version since the speed work
began has are used (``depthbins.cli._hydra.CONFIG_DIR``, the training config, ``DepthModule.model``
and ``optimizer_factory``, ``DepthPoseModel.forward``).
"""

from __future__ import annotations

import argparse
import json
import resource
import time


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--head", default="addv")
    ap.add_argument("--bins", type=int, default=32)
    ap.add_argument("--height", type=int, default=128)
    ap.add_argument("--width", type=int, default=416)
    ap.add_argument("--batch", type=int, default=8)
    ap.add_argument("--steps", type=int, default=3)
    ap.add_argument("--warmup", type=int, default=1)
    ap.add_argument("--override", action="append", default=[], help="more config overrides (e.g. accel.compile=true)")
    args = ap.parse_args()

    from depthbins.app.perf import tune_allocator

    tune_allocator()  # as the entry points do, before any tensor exists
    import hydra
    import torch
    import torch.nn.functional as F
    from hydra import compose, initialize_config_dir

    import depthbins
    from depthbins.cli._hydra import CONFIG_DIR
    from depthbins.geometry import DEFAULT_NORMALISED_K, scale_intrinsics

    overrides = [f"discretization={args.head}", f"bins={args.bins}", f"data.height={args.height}", f"data.width={args.width}",
                 f"data.batch_size={args.batch}", *args.override]
    with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base=None):
        cfg = compose(config_name="train", overrides=overrides)
    torch.manual_seed(0)
    module = hydra.utils.instantiate(cfg.model)
    model = module.model.train()
    optimizer = module.optimizer_factory(model.parameters())
    B, H, W = args.batch, args.height, args.width
    Ks, _ = scale_intrinsics(DEFAULT_NORMALISED_K, W, H, 4)
    K = [torch.from_numpy(k)[None].repeat(B, 1, 1).float() for k in Ks]
    frames = torch.rand(B, 3, 3, H, W)
    target = [frames[:, 0]] + [F.interpolate(frames[:, 0], scale_factor=1 / 2**s, mode="area") for s in range(1, 4)]

    def step() -> float:
        t0 = time.perf_counter()
        optimizer.zero_grad(set_to_none=True)
        out = model(target, [frames[:, 1:]], K, frames[:, 0], frames[:, 1:])
        out.losses.loss.backward()
        optimizer.step()
        return time.perf_counter() - t0

    for _ in range(args.warmup):
        step()
    times, now = [], []
    for _ in range(args.steps):
        times.append(step())
        now.append(resident_mib())
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(json.dumps({"step_s": times, "rss_mib": rss, "rss_now_mib": now, "src": str(depthbins.__file__)}), flush=True)


def resident_mib() -> float:
    """The process's resident set now (``VmRSS``), MiB; 0 where ``/proc`` has none."""
    try:
        with open("/proc/self/status") as f:
            return next((int(line.split()[1]) / 1024 for line in f if line.startswith("VmRSS:")), 0.0)
    except OSError:
        return 0.0


if __name__ == "__main__":
    main()
