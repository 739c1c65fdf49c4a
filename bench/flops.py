"""The training step's floating-point operations per head and shape (``torch.utils.flop_counter``:
convolutions and matrix products, forward and backward), and each head's count over the
continuous head's.

A head's count over the continuous one is the arithmetic it adds to the step: ADDV's probability
estimator is an N-channel 3×3 convolution at every decoder scale. Set beside the time ratio of
``bench/train_step.py``, it says whether that extra runs faster or slower per operation than the
step's average; the softmax, soft-argmax and occupancy passes over the volume move memory and are
not counted. Unlike a time, the count does not move between runs. One step of the job's model from
conf/ on random frames, ``accel.staging=off``. Prints figures; asserts nothing.

    python bench/flops.py [--heads continuous,addv-32,addv-128] [--shapes 64x192x4,96x320x8,128x416x8,192x640x12]
"""

from __future__ import annotations

import argparse

from peak_memory import training_step  # noqa: E402  (bench/, beside this file; it tunes the allocator first)
from torch.utils.flop_counter import FlopCounterMode  # noqa: E402

from train_step import HEADS, SHAPES  # noqa: E402


def step_flops(head: str, height: int, width: int, batch: int) -> float:
    """GFLOP of one training step (forward, backward and the optimiser's products)."""
    _, step = training_step(head, "off", height, width, batch)
    with FlopCounterMode(display=False) as counter:
        step()
    return counter.get_total_flops() / 1e9


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--heads", default=",".join(HEADS), help="the first is the reference")
    ap.add_argument("--shapes", default=",".join(SHAPES), help="height x width x batch, comma-separated")
    args = ap.parse_args()
    heads = args.heads.split(",")
    print(f"GFLOP of one training step (convolutions and matrix products), and over {heads[0]}'s")
    for shape in args.shapes.split(","):
        height, width, batch = (int(v) for v in shape.split("x"))
        counts = {head: step_flops(head, height, width, batch) for head in heads}
        cells = [f"{head} {n:.3f} ({n / counts[heads[0]]:.3f})" for head, n in counts.items()]
        print(f"  {shape}: " + ", ".join(cells), flush=True)


if __name__ == "__main__":
    main()
