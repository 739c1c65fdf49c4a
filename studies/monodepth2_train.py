"""Monodepth2's own training loop on a depthbins KITTI-format data root: the yardstick for "does
this set learn at this budget?".

It builds Monodepth2's real ``trainer.Trainer`` (imported at run time from a checkout at
``$MONODEPTH2_DIR`` through ``../shared/monodepth2-bench/md2_compat.py``; nothing of Monodepth2 is
copied here) with ``--weights_init scratch``, feeds it Monodepth2's own ``KITTIRAWDataset`` over the
root's ``splits/train_files.txt`` (its augmentation, its LANCZOS pyramid) and runs the body of its
``run_epoch`` (``process_batch`` → ``zero_grad`` → ``backward`` → ``step``, the StepLR step per
epoch) for ``--steps`` steps. Then Monodepth2's networks predict the test split's disparities and
depthbins' Eigen metric (equal to Monodepth2's ``evaluate_depth.py`` to 1e-6, median scaling)
scores them on the same images and with the same printout as ``studies/uniformizing_study.py``, so a
depthbins run and this one compare line by line.

    MONODEPTH2_DIR=/tmp/monodepth2 python -m studies.monodepth2_train --data-root /tmp/synth_b --size 96x320 \
        --steps 500 --out studies/records/uniformizing/b96_monodepth2_lr1e-4_500.json

``--loop depthbins`` keeps Monodepth2's data (its ``KITTIRAWDataset``: its resampling, flips,
colour jitter and shuffle) but trains depthbins' networks and objective (``DepthPoseModel``, the
same Adam) on its batches — half of a bisection between the two loops (the other half is
``studies/uniformizing_study.py``, depthbins' data and model). With ``--init monodepth2`` it starts
from Monodepth2's Trainer's initial weights and goes on from the same random state, so it sees
the batches and noise Monodepth2's run of the same ``--seed`` sees.

``--channels-last`` runs Monodepth2's own networks channels-last: the same initialisation, batches
and maths with other float32 round-off, to see whether a run's outcome survives a perturbation at
round-off level.

Monodepth2 has no seed option; ``--seed`` seeds torch, numpy and ``random`` before the Trainer is
built (its initialisation and the loader's shuffle and augmentation follow from them).
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import random
import tempfile
import time
from pathlib import Path

from studies.common import add_run_args, image_ext, load_monodepth2, monodepth2_compat, score_test  # noqa: E402
MD2_PART = {"encoder.pth": "encoder", "depth.pth": "depth", "pose_encoder.pth": "pose_encoder", "pose.pth": "pose"}  # weight file -> Trainer.models key


def build_trainer(md2, root: Path, H: int, W: int, batch: int, lr: float, ext: str, supervision: str, log_dir: str):
    """Monodepth2's ``(options, Trainer)`` from scratch on ``root`` (CPU, no workers; its printout muted)."""
    opt = md2.options.MonodepthOptions().parser.parse_args(
        ["--no_cuda", "--height", str(H), "--width", str(W), "--batch_size", str(batch), "--weights_init", "scratch",
         "--num_workers", "0", "--learning_rate", str(lr), "--log_dir", log_dir, "--data_path", str(root), "--model_name", "md2",
         "--frame_ids", *(["0"] if supervision == "s" else ["0", "-1", "1"])]
        + (["--png"] if ext == "png" else []) + (["--use_stereo"] if supervision != "m" else []))
    with contextlib.redirect_stdout(io.StringIO()):
        trainer = md2.trainer.Trainer(opt)
    return opt, trainer


def load_trainer_weights(trainer, model) -> None:
    """Monodepth2's Trainer's current weights into a depthbins ``DepthPoseModel`` (through a weights
    folder and ``load_monodepth2``, the path a user's Monodepth2 weights take)."""
    import torch

    from depthbins.networks.monodepth2_weights import FILES, load_monodepth2

    with tempfile.TemporaryDirectory(prefix="md2weights_") as tmp:
        for name in FILES:
            torch.save(trainer.models[MD2_PART[name]].state_dict(), f"{tmp}/{name}")
        load_monodepth2(model, tmp)


def train_dataset(md2, root: Path, opt, ext: str):
    """Monodepth2's ``KITTIRAWDataset`` over the root's ``splits/train_files.txt``, training mode, no depth."""
    lines = [line for line in (Path(root) / "splits" / "train_files.txt").read_text().split("\n") if line.strip()]
    dataset = md2.datasets.KITTIRAWDataset(str(root), lines, opt.height, opt.width, opt.frame_ids, 4, is_train=True, img_ext=f".{ext}")  # with "s" appended by Trainer
    dataset.load_depth = False  # the loss never reads it (Monodepth2 only logs depth metrics with it)
    return dataset


def depthbins_batch(inputs: dict) -> tuple:
    """A Monodepth2 batch (frames 0, -1, +1) as ``DepthPoseModel``'s arguments ``(target, sources, K,
    target_aug, sources_aug)``."""
    import torch

    target = [inputs[("color", 0, s)] for s in range(4)]
    sources = [torch.stack([inputs[("color", f, 0)] for f in (-1, 1)], 1)]
    K = [inputs[("K", s)] for s in range(4)]
    return target, sources, K, inputs[("color_aug", 0, 0)], torch.stack([inputs[("color_aug", f, 0)] for f in (-1, 1)], 1)


def main() -> None:
    ap = add_run_args(argparse.ArgumentParser(), steps=500)
    ap.add_argument("--loop", default="monodepth2", choices=["monodepth2", "depthbins"],
                    help="whose networks and objective train on Monodepth2's batches")
    ap.add_argument("--supervision", default="m", choices=["m", "s", "ms"], help="Monodepth2's M (frames 0 -1 1), S (--use_stereo --frame_ids 0), MS (--use_stereo, frames 0 -1 1)")
    ap.add_argument("--init", default="own", choices=["own", "monodepth2"],
                    help="--loop depthbins: its own initial draws, or Monodepth2's Trainer's (loaded; the same batches as Monodepth2's run of this seed)")
    ap.add_argument("--channels-last", action="store_true",
                    help="--loop monodepth2: its networks channels-last (the same maths, other round-off: the same run perturbed at float32 precision)")
    args = ap.parse_args()

    md2 = load_monodepth2()
    import numpy as np
    import torch

    from depthbins.data.datamodule import KittiDataModule
    from depthbins.metrics.health import disparity_health

    torch.set_num_threads(args.threads)
    random.seed(args.seed)
    np.random.seed(args.seed)
    torch.manual_seed(args.seed)
    H, W = (int(v) for v in args.size.split("x"))
    root = Path(args.data_root)
    ext = image_ext(root, args.img_ext)
    with tempfile.TemporaryDirectory(prefix="md2train_") as tmp:
        opt, trainer = build_trainer(md2, root, H, W, args.batch, args.lr, ext, args.supervision, tmp)
    dataset = train_dataset(md2, root, opt, ext)
    loader = torch.utils.data.DataLoader(dataset, args.batch, shuffle=True, num_workers=0, drop_last=True)

    if args.loop == "depthbins":
        if args.supervision != "m":
            raise SystemExit("--loop depthbins: monocular (M) only")
        from depthbins.stack import build_model

        states = torch.get_rng_state(), np.random.get_state(), random.getstate()
        torch.manual_seed(args.seed)
        db_model = build_model(["discretization=continuous", "model.channels_last=true"])
        if args.init == "monodepth2":  # Monodepth2's initial weights, then the random state Monodepth2's own run goes on from
            load_trainer_weights(trainer, db_model)
            torch.set_rng_state(states[0])
            np.random.set_state(states[1])
            random.setstate(states[2])
        db_opt = torch.optim.Adam(db_model.parameters(), args.lr)

        def train_step(inputs):
            out = db_model(*depthbins_batch(inputs))
            db_opt.zero_grad()
            out.losses.loss.backward()
            db_opt.step()
            return out.heads[0].disp.detach(), out.losses.loss
    else:
        if args.channels_last:
            for net in trainer.models.values():
                net.to(memory_format=torch.channels_last)
        trainer.set_train()

        def train_step(inputs):
            outputs, losses = trainer.process_batch(inputs)
            trainer.model_optimizer.zero_grad()
            losses["loss"].backward()
            trainer.model_optimizer.step()
            return outputs[("disp", 0)].detach(), losses["loss"]

    records, step, t0 = [], 0, time.time()
    while step < args.steps:
        trainer.model_lr_scheduler.step()  # run_epoch's first line (StepLR, 15 epochs)
        for inputs in loader:
            if step >= args.steps:
                break
            disp, loss = train_step(inputs)
            losses = {"loss": loss}
            if step % args.every == 0 or step == args.steps - 1:
                health = disparity_health(disp)
                records.append({"step": step, "loss": float(losses["loss"]), **{f"health/{k}": v for k, v in health.items()}})
                print(f"step {step:4d} loss {float(losses['loss']):.4f} spread {health['disp_spread']:.3f} pinned {health['pinned']:.3f} "
                      f"({time.time() - t0:.0f} s)", flush=True)
            step += 1

    dm = KittiDataModule(str(root), str(root / "splits"), H, W, batch_size=1, num_workers=0, val_depth_gt=False, img_ext=ext)
    dm.setup("test")
    trainer.set_eval()
    stereo = args.supervision != "m"  # Monodepth2's --eval_stereo: x5.4 (STEREO_SCALE_FACTOR), no median scaling
    if args.loop == "depthbins":
        db_model.eval()
        predict = lambda image: db_model.depth_net(image, scales=(0,))[0].disp  # noqa: E731
    else:
        predict = lambda image: trainer.models["depth"](trainer.models["encoder"](image))[("disp", 0)]  # noqa: E731
    result = score_test(dm, predict, args.test_images,
                        opt.min_depth, opt.max_depth, median_scaling=not stereo, scale_factor=5.4 if stereo else 1.0)
    if args.out:
        Path(args.out).parent.mkdir(parents=True, exist_ok=True)
        md2_dir = Path(monodepth2_compat().md2_dir())
        meta = {"monodepth2_commit": (md2_dir / "MD2_COMMIT").read_text().strip() if (md2_dir / "MD2_COMMIT").is_file() else None}
        Path(args.out).write_text(json.dumps({"args": vars(args), **meta, "records": records, "test": result, "seconds": time.time() - t0}, indent=1))


if __name__ == "__main__":
    main()
