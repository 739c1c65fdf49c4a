"""The arithmetic floor of a discrete head's step: what its logits convolutions alone cost, against
the continuous head's whole step, in the same rounds.

A discrete head with N bins adds, at each of the four decoder scales, a 3×3 convolution from the
decoder's C channels to N logits at that scale's resolution: at 416×128 and N = 128 that is
2·HW·9C·N = 1.96 GFLOP an image at scale 0 and 3.7 GFLOP over the four scales (about a ResNet-18
encoder's forward at this size), three times over in a step (forward, input gradient, weight
gradient). Whatever else a head does (softmax, soft-argmax, the occupancy of L_u), it cannot be
faster than those passes. This bench times them with the kernels the fused head uses
(:func:`depthbins.discretization.volume.conv3x3_backward`, chunked like the head) on random
channels-last features, B = 8, and reports per round

- ``floor N``: forward + input gradient + weight gradient at all scales;
- ``floor N + recompute``: plus the forward pass again at the scales whose volume is not kept
  (ADDV-128's scale 0, the memory target's price);

and the ratios ``(continuous step + floor) / continuous step``: a lower bound of ``ADDV-N /
continuous``, with bootstrap intervals over the rounds (``timing.py``), next to the measured ratio
of the full ADDV steps in the same rounds. Prints figures; asserts nothing.

    python bench/head_floor.py [--rounds 10]
"""

from __future__ import annotations

import argparse
import statistics
import time

import torch
import torch.nn.functional as F

from depthbins.app.perf import tune_allocator

tune_allocator()
from step_profile import CHANNELS, H, W, build, training_step  # noqa: E402  (bench/, beside this file)
from timing import load_average, ratio_interval, rotated, verdict  # noqa: E402

from depthbins.discretization import volume as V  # noqa: E402

BATCH = 8


def conv_passes(num_bins: int, recompute: bool):
    """A callable running the logits convolutions' forward and backward at every scale, chunked as
    the fused head chunks them (with the forward once more where the volume is not kept, if
    ``recompute``)."""
    work = []
    for s, ch in CHANNELS.items():
        h, w = H >> s, W >> s
        x = torch.randn(BATCH, ch, h + 2, w + 2).contiguous(memory_format=torch.channels_last)
        weight, bias = torch.randn(num_bins, ch, 3, 3) * 0.05, torch.zeros(num_bins)
        grad = torch.randn(BATCH, h, w, num_bins).permute(0, 3, 1, 2)  # channels-last, like the head's
        step = max(1, V.CHUNK_BYTES // (num_bins * h * w * 4))
        kept = BATCH * num_bins * h * w * 4 <= V.CACHE_BYTES
        work.append((x, weight, bias, grad, step, kept))

    def run():
        for x, weight, bias, grad, step, kept in work:
            for start in range(0, BATCH, step):
                sl = slice(start, min(BATCH, start + step))
                F.conv2d(x[sl], weight, bias)
                if recompute and not kept:
                    F.conv2d(x[sl], weight, bias)
                V.conv3x3_backward(grad[sl], x[sl], weight, [True, True, True])

    return run


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--rounds", type=int, default=10)
    args = ap.parse_args()
    torch.manual_seed(0)
    steps = {name: training_step(build(name, BATCH)) for name in ("continuous", "addv-32", "addv-128")}
    floors = {"floor 32": conv_passes(32, False), "floor 128": conv_passes(128, False), "floor 128 + recompute": conv_passes(128, True)}
    jobs = {**steps, **floors}
    for fn in jobs.values():  # warm-up
        fn()
        fn()
    t = {n: [] for n in jobs}
    print(f"load before {load_average()}; torch threads {torch.get_num_threads()}; B={BATCH}, {W}x{H}", flush=True)
    for r in range(args.rounds):
        for n in rotated(list(jobs), r):
            t0 = time.perf_counter()
            jobs[n]()
            t[n].append(time.perf_counter() - t0)
        print(f"  round {r + 1} " + ", ".join(f"{n} {t[n][-1]:.3f}" for n in jobs), flush=True)
    print(f"load after {load_average()}\n")
    cont = t["continuous"]
    print("median seconds: " + ", ".join(f"{n} {statistics.median(v):.3f}" for n, v in t.items()))
    for n, target_ in (("floor 32", 1.10), ("floor 128", 1.25), ("floor 128 + recompute", 1.25)):
        m, lo, hi = ratio_interval([(c + f) / c for c, f in zip(cont, t[n])])
        print(f"(continuous + {n}) / continuous: {m:.3f} [{lo:.3f}, {hi:.3f}]  (a lower bound; target <= {target_}: {verdict(lo, hi, target_)})")
    for n in ("addv-32", "addv-128"):
        m, lo, hi = ratio_interval([a / c for a, c in zip(t[n], cont)])
        floor = "floor 32" if n == "addv-32" else "floor 128 + recompute"
        e, elo, ehi = ratio_interval([(a - c) / f for a, c, f in zip(t[n], cont, t[floor])])
        print(f"{n} / continuous: {m:.3f} [{lo:.3f}, {hi:.3f}];  its excess over the continuous step / its {floor}: {e:.2f} [{elo:.2f}, {ehi:.2f}]")


if __name__ == "__main__":
    main()
