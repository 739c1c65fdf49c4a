"""Where the fused volume head's time goes inside real training steps (B = 8, 416x128, the job's
model from conf/, channels-last, allocator tuned): the head's own functions in
``depthbins.discretization.volume`` are wrapped with timers for the length of the run, so every
figure is a sum over the step's four scales, forward and backward, measured in the step itself
rather than on isolated tensors.

Parts: ``logits conv`` (``Volume.chunk_logits``: the forward's convolution at every scale plus the
backward's recomputation of a volume that is not kept), ``conv backward`` (``conv3x3_backward``:
input, weight and bias gradients; ``of which weight grad``: the im2col product), and the arithmetic
between them — eager: ``softmax``, ``bracket`` (the backward's ``(pixels, k) x (k, N)`` product),
``contract bins`` (the soft-argmax and the occupancy term's ``Σₙ Pₙ g_Tₙ``), ``contract pixels``
(the occupancy and the bins' gradient); with ``loss.compile``, the compiled graphs per chunk
(``fused forward``, ``fused grad`` of a kept chunk, ``fused recomputed grad`` with its softmax).
The networks' own calls of ``conv3x3_backward`` (``networks/cpu_conv.py``, which shares it and its
weight gradient) are timed apart, as ``networks' conv backward``, so the head's parts are the
head's alone. Each figure is the median over ``--rounds`` of the mean of 2 steps, in ms a step. Prints figures;
asserts nothing.

    python bench/head_parts.py [--head addv-128] [--rounds 3] [--compile]
"""

from __future__ import annotations

import argparse
import statistics
import time

from depthbins.app.perf import tune_allocator

tune_allocator()
import depthbins.discretization.volume as V  # noqa: E402
from step_profile import build, training_step  # noqa: E402  (bench/, beside this file)
from timing import load_average  # noqa: E402

EAGER_PARTS = {"softmax_bins": "softmax", "_bracket": "bracket", "contract_bins": "contract bins", "contract_pixels": "contract pixels"}
SHARED_PARTS = {"conv3x3_backward": "conv backward", "conv3x3_weight_grad": "of which weight grad"}


def _timed(fn, key: str, acc: dict):
    def wrapper(*args, **kwargs):
        t0 = time.perf_counter()
        out = fn(*args, **kwargs)
        acc[key] = acc.get(key, 0.0) + time.perf_counter() - t0
        return out

    return wrapper


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--head", default="addv-128")
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--compile", action="store_true")
    args = ap.parse_args()
    acc: dict[str, float] = {}
    # inside a compiled graph a timer would break it: with --compile only the graphs' outer calls are timed
    wrapped = {**SHARED_PARTS, **({} if args.compile else EAGER_PARTS)}
    # the networks' convolutions share conv3x3_backward and its weight gradient
    # (depthbins.networks.cpu_conv): their calls are timed apart, so the head's parts stay the head's
    import depthbins.networks.cpu_conv as net_conv

    in_networks = [False]
    head_backward = V.conv3x3_backward

    def networks_backward(*args, **kwargs):
        in_networks[0] = True
        try:
            return head_backward(*args, **kwargs)
        finally:
            in_networks[0] = False

    net_conv.conv3x3_backward = _timed(networks_backward, "networks' conv backward (not the head's)", acc)
    def head_only(fn, key):  # timed when the head calls it, not when the networks' backward does
        timed = _timed(fn, key, acc)
        return lambda *a, **k: fn(*a, **k) if in_networks[0] else timed(*a, **k)

    for name, key in wrapped.items():
        setattr(V, name, head_only(getattr(V, name), key))
    V.Volume.chunk_logits = _timed(V.Volume.chunk_logits, "logits conv", acc)
    compiled_form = V.compiled_form
    names = {"fused_forward_chunk": "fused forward", "fused_logits_grad": "fused grad", "fused_recomputed_grad": "fused recomputed grad"}
    V.compiled_form = lambda fn: _timed(compiled_form(fn), names.get(fn.__name__, fn.__name__), acc)
    step = training_step(build(args.head, 8, args.compile))
    step()
    step()  # warm-up (and the compilation)
    print(f"{args.head}, {'compiled' if args.compile else 'eager'}; load before {load_average()}", flush=True)
    per_round, steps = [], []
    for r in range(args.rounds):
        acc.clear()
        t0 = time.perf_counter()
        step()
        step()
        steps.append((time.perf_counter() - t0) / 2)
        per_round.append({k: v / 2 for k, v in acc.items()})
        print(f"  round {r + 1}: step {steps[-1]:.3f} s " + " ".join(f"{k} {1e3 * v:.0f}" for k, v in sorted(per_round[-1].items())), flush=True)
    print(f"load after {load_average()}")
    print(f"\nms a step (median over {args.rounds} rounds), step {statistics.median(steps):.3f} s")
    for key in sorted({k for r in per_round for k in r}):
        print(f"  {key:<24} {1e3 * statistics.median(r.get(key, 0.0) for r in per_round):7.0f}")


if __name__ == "__main__":
    main()
