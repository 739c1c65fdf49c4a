"""One training step of depthbins against one step of Monodepth2's own ``Trainer.process_batch`` on
the same batch (Monodepth2's ``KITTIRAWDataset``) and the same weights (Monodepth2's, loaded into
depthbins' networks with ``load_monodepth2``), the same tie-breaking noise: the loss, the scale-0
disparity, the two poses and every parameter's gradient, relative difference per tensor (lines over
1e-3 are printed). ``--channels-last`` runs depthbins' networks channels-last, as the job does.

``--steps N`` then goes on in lockstep: both loops take Adam steps (the same learning rate) on the
same batches with the same noise, and every step prints both losses and how far depthbins'
parameters have drifted from Monodepth2's (relative norm of the difference over all parameters).
Round-off alone drifts them apart slowly and smoothly; a real difference in the step shows as a
loss gap that opens within a few steps.

    MONODEPTH2_DIR=/tmp/monodepth2 python -m studies.monodepth2_step_check --data-root /tmp/synth_b [--channels-last]
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
from studies.monodepth2_train import MD2_PART, build_trainer, depthbins_batch, load_trainer_weights, train_dataset  # noqa: E402
from studies.common import image_ext, load_monodepth2  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--data-root", default=str(ROOT / "data" / "synthetic_kitti"))
    ap.add_argument("--img-ext", default=None, help="jpg | png (default: what the data root's synth_config.txt says, else jpg)")
    ap.add_argument("--size", default="96x320")
    ap.add_argument("--batch", type=int, default=4)
    ap.add_argument("--channels-last", action="store_true")
    ap.add_argument("--steps", type=int, default=1, help="steps in lockstep (the first one is compared gradient by gradient)")
    ap.add_argument("--lr", type=float, default=1e-4)
    ap.add_argument("--control", action="store_true",
                    help="--steps: run Monodepth2 against a channels-last copy of itself instead of depthbins (how fast round-off alone drifts)")
    args = ap.parse_args()

    md2 = load_monodepth2()
    import torch

    from depthbins.stack import build_model
    from depthbins.networks.monodepth2_weights import FILES

    torch.manual_seed(0)
    root, (H, W) = Path(args.data_root), (int(v) for v in args.size.split("x"))
    ext = image_ext(root, args.img_ext)
    with tempfile.TemporaryDirectory(prefix="md2step_") as tmp:
        opt, trainer = build_trainer(md2, root, H, W, args.batch, args.lr, ext, "m", tmp)
        batches = iter(torch.utils.data.DataLoader(train_dataset(md2, root, opt, ext), args.batch, shuffle=True, drop_last=True))
        inputs = next(batches)
    model = build_model(["discretization=continuous", f"model.channels_last={str(args.channels_last).lower()}"])
    load_trainer_weights(trainer, model)
    trainer.set_train()
    model.train()
    torch.manual_seed(5)  # the same tie-breaking noise for both
    outputs, losses = trainer.process_batch(inputs)
    losses["loss"].backward()
    torch.manual_seed(5)
    out = model(*depthbins_batch(inputs))
    out.losses.loss.backward()
    print("loss md2", float(losses["loss"]), "depthbins", float(out.losses.loss))
    print("disp0 max diff", float((outputs[("disp", 0)] - out.heads[0].disp).abs().max()))
    for i, f in enumerate((-1, 1)):
        print("T", f, float((outputs[("cam_T_cam", 0, f)] - out.T[:, i]).abs().max()))
    for name, (net, part) in FILES.items():
        theirs, ours = trainer.models[MD2_PART[name]], getattr(getattr(model, net), part)
        worst, count = 0.0, 0
        for (n1, p1), (n2, p2) in zip(theirs.named_parameters(), ours.named_parameters()):
            if p1.grad is None or p2.grad is None:  # the encoders' unused fc layer
                continue
            rel = float((p1.grad - p2.grad).norm() / (p1.grad.norm() + 1e-20))
            if rel > 1e-3:
                count += 1
                print(name, n1, n2, f"rel {rel:.3g}  |g| {float(p1.grad.norm()):.3g} vs {float(p2.grad.norm()):.3g}")
            worst = max(worst, rel)
        print(name, "worst rel grad diff", worst, "n>1e-3:", count)
    if args.steps > 1:
        theirs = [p for name in FILES for p in trainer.models[MD2_PART[name]].parameters()]
        if args.control:
            with tempfile.TemporaryDirectory(prefix="md2step_") as tmp:
                _, twin = build_trainer(md2, root, H, W, args.batch, args.lr, ext, "m", tmp)
            for name in FILES:
                twin.models[MD2_PART[name]].load_state_dict(trainer.models[MD2_PART[name]].state_dict())
                twin.models[MD2_PART[name]].to(memory_format=torch.channels_last)
            twin.set_train()
            second = (_md2_step(twin), [p for name in FILES for p in twin.models[MD2_PART[name]].parameters()], twin.model_optimizer, "md2-channels-last")
            torch.manual_seed(5)  # step 0 with the same noise
            twin_losses = twin.process_batch(inputs)[1]
            twin_losses["loss"].backward()
            first_losses = (float(losses["loss"]), float(twin_losses["loss"]))
        else:
            ours = [p for name, (net, part) in FILES.items() for p in getattr(getattr(model, net), part).parameters()]
            second = (_depthbins_step(model), ours, torch.optim.Adam(ours, args.lr), "depthbins")
            first_losses = (float(losses["loss"]), float(out.losses.loss))
        lockstep((_md2_step(trainer), theirs, trainer.model_optimizer, "md2"), second, first_losses, batches, args.steps)


def _md2_step(trainer):
    def step(inputs):
        _, losses = trainer.process_batch(inputs)
        losses["loss"].backward()
        return float(losses["loss"])
    return step


def _depthbins_step(model):
    def step(inputs):
        out = model(*depthbins_batch(inputs))
        out.losses.loss.backward()
        return float(out.losses.loss)
    return step


def lockstep(first, second, first_losses, batches, steps: int) -> None:
    """Steps 0..``steps - 1`` of two loops side by side, each ``(step(inputs) -> loss after its
    backward, parameters, optimizer, name)``; step 0's gradients are already in place."""
    import torch

    (step_a, params_a, opt_a, name_a), (step_b, params_b, opt_b, name_b) = first, second
    assert [p.shape for p in params_a] == [p.shape for p in params_b], "parameter order differs"
    for step in range(steps):
        if step:
            inputs = next(batches)
            opt_a.zero_grad()
            opt_b.zero_grad()
            torch.manual_seed(step)
            loss_a = step_a(inputs)
            torch.manual_seed(step)
            loss_b = step_b(inputs)
        else:
            loss_a, loss_b = first_losses
        opt_a.step()
        opt_b.step()
        with torch.no_grad():
            drift = torch.sqrt(sum(((a - b.contiguous()) ** 2).sum() for a, b in zip(params_a, params_b)) / sum((a ** 2).sum() for a in params_a))
        print(f"step {step:3d} loss {name_a} {loss_a:.6f} {name_b} {loss_b:.6f} rel gap {abs(loss_a - loss_b) / loss_a:.2e}  "
              f"param drift {float(drift):.2e}", flush=True)


if __name__ == "__main__":
    main()
