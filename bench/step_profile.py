"""Where a discrete head's training step goes, against the continuous head's, in one process.

For each head (continuous, ADDV-32, ADDV-128) at B = 8, 416x128, channels-last, the job's fused Adam:

- ``step``: the full training step (both networks, all losses at 4 scales, backward, Adam);
- ``nets``: the same networks forward and backward with a trivial loss (the mean disparities and the
  poses' sum) — so ``step − nets`` is the objective's share, the uniformizing loss's reads of the
  volume included;
- per scale, the head alone on fixed decoder features (forward + backward): ``head``, with a
  disparity-only loss; for ADDV also its parts, ``bins`` (the bins generator) and ``volume`` (the
  logits convolution, the fused softmax volume and the soft-argmax), and ``head+Lu`` (the
  disparity and the uniformizing loss on the head's volume, as the objective reads it).

Every figure is the median over ``--rounds`` rounds (heads interleaved, order rotated) of the median
of ``--steps`` timed calls after one warm-up. Prints figures (the speed issue's profile).

    python bench/step_profile.py [--batch 8] [--rounds 3] [--steps 3]
"""

from __future__ import annotations

import argparse
import statistics

import torch

from timing import head_overrides, load_average, median_call_time, rotated

H, W = 128, 416
CHANNELS = {0: 16, 1: 32, 2: 64, 3: 128}  # the decoder's channels at each head's scale


def build(name: str, batch: int, compiled: bool = False, height: int = H, width: int = W, product_weight_grad: bool | None = None,
          extra: tuple[str, ...] = ()):
    """``(model, fused Adam, K, frames, target)`` for ``continuous`` / ``addv-<N>``: the job's model
    from conf/ (``loss.compile`` as given; ``model.product_weight_grad`` the config's unless given),
    random frames at ``width x height`` (416x128); ``extra``: more config overrides."""
    from depthbins.geometry import DEFAULT_NORMALISED_K, scale_intrinsics
    from depthbins.stack import build_model

    torch.manual_seed(0)
    overrides = [*head_overrides(name), f"loss.compile={str(compiled).lower()}"]
    if product_weight_grad is not None:
        overrides.append(f"model.product_weight_grad={str(product_weight_grad).lower()}")
    overrides.extend(extra)
    model = build_model(overrides)
    opt = torch.optim.Adam(model.parameters(), 1e-4, fused=True)
    Ks, _ = scale_intrinsics(DEFAULT_NORMALISED_K, width, height, 4)
    K = [torch.from_numpy(k)[None].repeat(batch, 1, 1) for k in Ks]
    frames = torch.rand(batch, 3, 3, height, width)
    target = [torch.nn.functional.interpolate(frames[:, 0], scale_factor=1 / 2**s, mode="area") if s else frames[:, 0] for s in range(4)]
    return model, opt, K, frames, target


def training_step(built):
    """The full training step (zero the gradients, forward, loss backward, Adam) of :func:`build`'s result."""
    model, opt, K, frames, target = built

    def step():
        opt.zero_grad(set_to_none=True)
        model(target, [frames[:, 1:]], K, frames[:, 0], frames[:, 1:]).losses.loss.backward()
        opt.step()

    return step


def measure(name: str, batch: int, steps: int) -> dict[str, float]:
    from depthbins.losses.uniformizing import uniformizing_loss

    built = build(name, batch)
    model, opt, K, frames, target = built
    step = training_step(built)

    def nets():
        opt.zero_grad(set_to_none=True)
        x = frames[:, 0].contiguous(memory_format=torch.channels_last)
        heads = model.depth_net(x)
        (sum(o.disp.mean() for o in heads.values()) + model.poses(x, frames[:, 1:]).sum()).backward()
        opt.step()

    out = {"step": median_call_time(step, steps), "nets": median_call_time(nets, steps)}
    for s, ch in CHANNELS.items():
        head = model.depth_net.decoder.head(s)
        feats = torch.randn(batch, ch, H >> s, W >> s).contiguous(memory_format=torch.channels_last).requires_grad_(True)

        def head_only():
            head(feats).disp.mean().backward()

        out[f"head s{s}"] = median_call_time(head_only, steps)
        if name != "continuous":

            def bins_only():
                head.bins_for(feats).sum().backward()

            def volume_only():
                bins = head.bins_for(feats).detach()
                disp, _ = head.prob.fused(feats, bins)
                disp.mean().backward()

            def with_lu():
                o = head(feats)
                (o.disp.mean() + uniformizing_loss(None, None, volume=o.volume)).backward()

            out[f"bins s{s}"] = median_call_time(bins_only, steps)
            out[f"volume s{s}"] = median_call_time(volume_only, steps)
            out[f"head+Lu s{s}"] = median_call_time(with_lu, steps)
    return out


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--batch", type=int, default=8)
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--steps", type=int, default=3)
    args = ap.parse_args()
    names = ["continuous", "addv-32", "addv-128"]
    print(f"load average before: {load_average()}; torch threads {torch.get_num_threads()}", flush=True)
    results: dict[str, list[dict[str, float]]] = {n: [] for n in names}
    for r in range(args.rounds):
        for name in rotated(names, r):
            results[name].append(measure(name, args.batch, args.steps))
            print(f"  round {r + 1} {name}: step {results[name][-1]['step']:.3f} s", flush=True)
    print(f"load average after: {load_average()}")
    keys = list(results["addv-128"][0])
    print(f"\nB={args.batch}, {W}x{H}; medians over {args.rounds} rounds, seconds (forward + backward)")
    print(f"{'part':<14}" + "".join(f"{n:>12}" for n in names) + f"{'addv-32 - cont':>16}{'addv-128 - cont':>17}")
    for key in keys:
        med = {n: statistics.median(x[key] for x in results[n]) if key in results[n][0] else None for n in names}
        cells = "".join(f"{med[n]:>12.4f}" if med[n] is not None else f"{'-':>12}" for n in names)
        diffs = "".join(f"{med[n] - med['continuous']:>+16.4f}" if med[n] is not None and med["continuous"] is not None else f"{'':>16}" for n in names[1:])
        print(f"{key:<14}{cells}{diffs}")


if __name__ == "__main__":
    main()
