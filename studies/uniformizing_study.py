"""Why a volume stalls: a short from-scratch training run that records, every few steps, the
gradients of the photometric part (L_p + α₂ L_smooth) and of the uniformizing part (α₃ L_u) at the
scale-0 probability estimator's logits convolution (its bias gradient is the sum over pixels of the
logit gradients — the coherent push an optimiser sees), the cosine between them, the size of Adam's
update of that bias, and the head's health (:mod:`depthbins.metrics.health`); then the Eigen
metrics on the test split against the constant-depth predictor.

The numbers and curves of ``docs/uniformizing.md`` come from this script (the command lines are in
the document). It is a plain loop over depthbins' own parts (the DataModule, DepthPoseModel, the
objective, Adam, the batched colour jitter), not the Lightning job, so that the gradients of the two
parts can be taken separately on the same step.

    python -m studies.uniformizing_study --norm abs --steps 300 --out studies/records/uniformizing/abs.json
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

from studies.common import add_run_args, image_ext, score_test  # noqa: E402


def main() -> None:
    ap = add_run_args(argparse.ArgumentParser(), steps=300)
    ap.add_argument("--strategy", default="addv", choices=["addv", "ud", "sid", "continuous"])
    ap.add_argument("--bins", type=int, default=32)
    ap.add_argument("--tau", type=float, default=0.5)
    ap.add_argument("--norm", default="abs")
    ap.add_argument("--delta", type=float, default=None)
    ap.add_argument("--alpha3", type=float, default=1.0)
    ap.add_argument("--alpha3-warmup", type=int, default=0)
    ap.add_argument("--logits-init", default="default")
    ap.add_argument("--save-weights", default=None, help="write the trained depth net's state dict here (to look at a failed run)")
    ap.add_argument("--resampler", default="fast", choices=["fast", "exact"], help="data.resampler: fast (OpenCV INTER_AREA) or exact (Monodepth2's PIL chain)")
    args = ap.parse_args()

    import torch

    from depthbins.app.perf import tune_allocator
    from depthbins.data.augment import FrameColorJitter
    from depthbins.data.datamodule import KittiDataModule
    from depthbins.stack import build_model
    from depthbins.lightning.module import DepthModule
    from depthbins.metrics.health import head_health

    tune_allocator()
    torch.set_num_threads(args.threads)
    torch.manual_seed(args.seed)
    H, W = (int(v) for v in args.size.split("x"))
    root = Path(args.data_root)
    ext = image_ext(root, args.img_ext)
    dm = KittiDataModule(str(root), str(root / "splits"), H, W, batch_size=args.batch, num_workers=0, resampler=args.resampler, seed=args.seed, val_depth_gt=False, img_ext=ext)
    dm.setup("fit")
    dm.setup("test")
    # the model the training job builds from conf/ with these overrides (depthbins.stack.build_model)
    # one backward over the step (accel.staging=off): the study differentiates the loss's parts one by one
    overrides = ["accel.staging=off", f"discretization={args.strategy}", f"loss.uniformizing_weight={args.alpha3}", f"loss.uniformizing_norm={args.norm}",
                 f"loss.uniformizing_warmup_steps={args.alpha3_warmup}", f"loss.uniformizing_delta={'null' if args.delta is None else args.delta}"]
    if args.strategy != "continuous":
        overrides += [f"bins={args.bins}", f"temperature={args.tau}", f"discretization.logits_init={args.logits_init}"]
    model = build_model(overrides)
    opt = torch.optim.Adam(model.parameters(), args.lr)
    jitter = FrameColorJitter()
    head0 = model.depth_net.decoder.head(0)
    conv = head0.prob.logits.conv if hasattr(head0, "prob") else head0.conv
    records, step, t0 = [], 0, time.time()
    while step < args.steps:
        for batch in dm.train_dataloader():
            if step >= args.steps:
                break
            target, sources, K = DepthModule.unpack(batch)
            frames = torch.cat([target[0][:, None], sources[0]], 1)
            seen = jitter(frames)
            out = model(target, sources, K, seen[:, 0], seen[:, 1:], step=step)
            record = None
            if step % args.every == 0 or step == args.steps - 1:
                record = {"step": step, "loss": float(out.losses.loss), **{f"health/{k}": v for k, v in head_health(out.heads[0]).items()}}
                for name, part in out.losses.parts.items():
                    record[f"part/{name}"] = float(part)
                    if part.requires_grad:
                        gw, gb = torch.autograd.grad(part, [conv.weight, conv.bias], retain_graph=True, allow_unused=True)
                        record[f"grad_w/{name}"] = float(gw.norm()) if gw is not None else 0.0
                        record[f"grad_b/{name}"] = float(gb.norm()) if gb is not None else 0.0
                        record[f"_gb/{name}"] = gb.detach().clone() if gb is not None else None
                gp, gu = record.pop("_gb/photometric", None), record.pop("_gb/uniformizing", None)
                if gp is not None and gu is not None:
                    record["cos_b"] = float(torch.nn.functional.cosine_similarity(gp.flatten(), gu.flatten(), dim=0))
                bias_before = conv.bias.detach().clone()
            opt.zero_grad(set_to_none=True)
            out.losses.loss.backward()
            opt.step()
            if record is not None:
                record["adam_step_b"] = float((conv.bias.detach() - bias_before).norm())
                records.append(record)
                h = record
                print(f"step {step:4d} loss {h['loss']:.4f} spread {h['health/disp_spread']:.3f} max_p {h.get('health/max_prob', float('nan')):.3f} "
                      f"|g_b| p {h.get('grad_b/photometric', 0):.2e} u {h.get('grad_b/uniformizing', 0):.2e} cos {h.get('cos_b', float('nan')):+.2f} "
                      f"({time.time() - t0:.0f} s)", flush=True)
            step += 1
    model.eval()
    if args.save_weights:
        torch.save(model.depth_net.state_dict(), args.save_weights)
    result = score_test(dm, lambda image: model.depth_net(image, scales=(0,))[0].disp, args.test_images)
    if args.out:
        Path(args.out).parent.mkdir(parents=True, exist_ok=True)
        Path(args.out).write_text(json.dumps({"args": vars(args), "records": records, "test": result, "seconds": time.time() - t0}, indent=1))


if __name__ == "__main__":
    main()
