"""The discrete heads' step against the continuous head's, all three in one process: full training
steps (B = 8, 416x128, the job's models from conf/, fused Adam, allocator tuned), one step of each
per round in a rotated order, the per-round ratio's median with a bootstrap 95 % interval and the
issue-23 targets' verdicts (ADDV-32 <= 1.10x, ADDV-128 <= 1.25x). Beside bench/train_step.py (a
process per configuration, peak RSS, Monodepth2's real step): steps here are seconds apart, so a
ratio sees less of the machine's drift. Prints figures; asserts nothing.

    python bench/heads_ab.py ROUNDS eager|compile
"""

from __future__ import annotations

import statistics
import sys
import time

from depthbins.app.perf import tune_allocator

tune_allocator()
import torch  # noqa: E402

from depthbins.geometry import DEFAULT_NORMALISED_K, scale_intrinsics  # noqa: E402
from depthbins.stack import build_model  # noqa: E402
from timing import load_average, ratio_interval, rotated, verdict  # noqa: E402  (bench/, beside this file)


def main() -> None:
    rounds, compiled = int(sys.argv[1]), sys.argv[2] == "compile"
    H, W, B = 128, 416, 8
    names = ["continuous", "addv-32", "addv-128"]
    def make(n):
        torch.manual_seed(0)
        head = ["discretization=continuous"] if n == "continuous" else ["discretization=addv", f"bins={n.split('-')[1]}"]
        model = build_model([*head, f"loss.compile={str(compiled).lower()}"])
        opt = torch.optim.Adam(model.parameters(), 1e-4, fused=True)
        return model, opt
    Ks, _ = scale_intrinsics(DEFAULT_NORMALISED_K, W, H, 4)
    K = [torch.from_numpy(k)[None].repeat(B, 1, 1) for k in Ks]
    frames = torch.rand(B, 3, 3, H, W)
    target = [torch.nn.functional.interpolate(frames[:, 0], scale_factor=1 / 2**s, mode="area") if s else frames[:, 0] for s in range(4)]
    built = {n: make(n) for n in names}
    def step(n):
        model, opt = built[n]
        opt.zero_grad(set_to_none=True)
        model(target, [frames[:, 1:]], K, frames[:, 0], frames[:, 1:]).losses.loss.backward()
        opt.step()
    for n in names: step(n); step(n)
    t = {n: [] for n in names}
    print(f"{'compiled' if compiled else 'eager'}; load before", load_average(), flush=True)
    for r in range(rounds):
        for n in rotated(names, r):
            t0 = time.perf_counter(); step(n); t[n].append(time.perf_counter() - t0)
        print(f"  round {r + 1}", {n: round(t[n][-1], 3) for n in names}, flush=True)
    print("load after", load_average())
    for n, target_ in (("addv-32", 1.10), ("addv-128", 1.25)):
        m, lo, hi = ratio_interval([a / b for a, b in zip(t[n], t["continuous"])])
        print(f"{n} / continuous: {m:.3f} [{lo:.3f}, {hi:.3f}]  target <= {target_}: {verdict(lo, hi, target_)}  (median step {statistics.median(t[n]):.3f} s)")
    print(f"continuous median step {statistics.median(t['continuous']):.3f} s")


if __name__ == "__main__":
    main()
