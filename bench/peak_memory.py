"""The training step's peak of live tensors per head and staging (``accel.staging``), from
``torch.profiler``'s memory events: one step after a warm-up step of the job's model from conf/
(random frames), the running sum of the allocations and frees it records and its maximum above the
step's start. Unlike peak RSS, which moves between processes of one configuration (glibc's arenas),
this is the same from run to run. Prints figures; asserts nothing.

    python bench/peak_memory.py [--heads continuous,addv-128] [--stagings off,scales,images] [--shape 128x416x8]
"""

from __future__ import annotations

import argparse

from depthbins.app.perf import tune_allocator

tune_allocator()
import torch  # noqa: E402
import torch.nn.functional as F  # noqa: E402
from torch.profiler import ProfilerActivity, profile  # noqa: E402


def training_step(head: str, staging: str, height: int, width: int, batch: int, overrides: tuple[str, ...] = ()):
    """The job's training step (``bench/step_worker.py``'s, in this process) with more config ``overrides``:
    ``(model, step)``, ``step()`` one training step. ``head``: ``addv-128``, or with overrides of its
    own, ``addv-128+discretization.logits_kernel=1``."""
    from depthbins.geometry import DEFAULT_NORMALISED_K, scale_intrinsics
    from depthbins.stack import compose_config
    import hydra

    head, *own = head.split("+")
    name, _, bins = head.partition("-")
    cfg = compose_config([f"discretization={name}", f"bins={bins or 32}", f"data.height={height}", f"data.width={width}", f"accel.staging={staging}",
                          *overrides, *own])
    torch.manual_seed(0)
    module = hydra.utils.instantiate(cfg.model)
    model, optimizer = module.model.train(), module.optimizer_factory(module.model.parameters())
    Ks, _ = scale_intrinsics(DEFAULT_NORMALISED_K, width, height, 4)
    K = [torch.from_numpy(k)[None].repeat(batch, 1, 1).float() for k in Ks]
    frames = torch.rand(batch, 3, 3, height, width)
    target = [frames[:, 0]] + [F.interpolate(frames[:, 0], scale_factor=1 / 2**s, mode="area") for s in range(1, 4)]

    def step():
        optimizer.zero_grad(set_to_none=True)
        model(target, [frames[:, 1:]], K, frames[:, 0], frames[:, 1:]).losses.loss.backward()
        optimizer.step()

    return model, step


def peak_live(step) -> float:
    """Peak MB of live tensors above the step's start, over one profiled step."""
    with profile(activities=[ProfilerActivity.CPU], profile_memory=True) as prof:
        step()
    events = sorted((e.time_range.start, e.cpu_memory_usage if e.name == "[memory]" else e.self_cpu_memory_usage) for e in prof.events())
    live = peak = 0
    for _, m in events:
        live += m or 0
        peak = max(peak, live)
    return peak / 2**20


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--heads", default="continuous,addv-128")
    ap.add_argument("--stagings", default="off,scales,images")
    ap.add_argument("--shape", default="128x416x8", help="height x width x batch")
    args = ap.parse_args()
    height, width, batch = (int(v) for v in args.shape.split("x"))
    print(f"Peak of live tensors in one training step, {width}x{height}, B = {batch}")
    for staging in args.stagings.split(","):
        for head in args.heads.split(","):
            _, step = training_step(head, staging, height, width, batch)
            step()  # warm-up
            print(f"  {head:12s} staging={staging:7s} {peak_live(step):6.0f} MB above the step's start", flush=True)
            del step


if __name__ == "__main__":
    main()
