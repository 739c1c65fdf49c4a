"""The staged backward against one backward over the step (``loss.staged_backward`` true / false), per
head, in one process: full training steps (B = 8, 416x128, the job's models from conf/, fused Adam,
allocator tuned), every (head, staging) pair once per round in a rotated order, and the per-round
ratios' median with a bootstrap 95 % interval: staged / not per head, and each discrete head over the
continuous one with either setting. Prints figures; asserts nothing.

    python bench/staged_ab.py ROUNDS [eager|compile] [continuous,addv-128]
"""

from __future__ import annotations

import statistics
import sys
import time

from depthbins.app.perf import tune_allocator

tune_allocator()
import torch  # noqa: E402
from timing import head_overrides, load_average, ratio_interval, rotated  # noqa: E402  (bench/, beside this file)

from depthbins.geometry import DEFAULT_NORMALISED_K, scale_intrinsics  # noqa: E402
from depthbins.stack import build_model  # noqa: E402

B, H, W = 8, 128, 416


def main() -> None:
    rounds = int(sys.argv[1])
    compiled = "true" if len(sys.argv) > 2 and sys.argv[2] == "compile" else "false"
    heads = (sys.argv[3] if len(sys.argv) > 3 else "continuous,addv-128").split(",")
    Ks, _ = scale_intrinsics(DEFAULT_NORMALISED_K, W, H, 4)
    K = [torch.from_numpy(k)[None].repeat(B, 1, 1) for k in Ks]
    frames = torch.rand(B, 3, 3, H, W)
    target = [torch.nn.functional.interpolate(frames[:, 0], scale_factor=1 / 2**s, mode="area") if s else frames[:, 0] for s in range(4)]

    def make(head: str, staged: str):
        torch.manual_seed(0)
        model = build_model([*head_overrides(head), f"loss.compile={compiled}", f"loss.staged_backward={staged}"])
        opt = torch.optim.Adam(model.parameters(), 1e-4, fused=True)

        def step():
            opt.zero_grad(set_to_none=True)
            model(target, [frames[:, 1:]], K, frames[:, 0], frames[:, 1:]).losses.loss.backward()
            opt.step()

        return step

    names = [(h, s) for h in heads for s in ("false", "true")]
    steps = {k: make(*k) for k in names}
    for k in names:  # warm-up (and, compiled, the compilation)
        steps[k]()
        steps[k]()
    t = {k: [] for k in names}
    print(f"{'compiled' if compiled == 'true' else 'eager'}; load before", load_average(), flush=True)
    for r in range(rounds):
        for k in rotated(names, r):
            t0 = time.perf_counter()
            steps[k]()
            t[k].append(time.perf_counter() - t0)
        print(f"  round {r + 1}", {f"{h}/staged={s}": round(t[h, s][-1], 3) for h, s in names}, flush=True)
    print("load after", load_average())
    for k in names:
        print(f"{k[0]} staged={k[1]}: median step {statistics.median(t[k]):.3f} s")
    for h in heads:
        m, lo, hi = ratio_interval([a / b for a, b in zip(t[h, "true"], t[h, "false"])])
        print(f"{h}: staged / one backward {m:.3f} [{lo:.3f}, {hi:.3f}]")
    if "continuous" in heads:
        for h in heads:
            if h == "continuous":
                continue
            for s in ("false", "true"):
                m, lo, hi = ratio_interval([a / b for a, b in zip(t[h, s], t["continuous", s])])
                print(f"{h} / continuous, staged={s}: {m:.3f} [{lo:.3f}, {hi:.3f}]")


if __name__ == "__main__":
    main()
