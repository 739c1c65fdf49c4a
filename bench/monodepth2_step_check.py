"""One training step of depthbins against one step of Monodepth2's own ``Trainer.process_batch`` on
the same batch (Monodepth2's ``KITTIRAWDataset``) and the same weights (Monodepth2's, loaded into
depthbins' networks with ``load_monodepth2``), the same tie-breaking noise: the loss, the scale-0
disparity, the two poses and every parameter's gradient, relative difference per tensor (lines over
1e-3 are printed). ``--channels-last`` runs depthbins' networks channels-last, as the job does.

    MONODEPTH2_DIR=/tmp/monodepth2 python bench/monodepth2_step_check.py --data-root /tmp/synth_b [--channels-last]
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import warnings
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))
sys.path.insert(0, str(ROOT / "bench"))
from monodepth2_train import MD2_BENCH, build_trainer, depthbins_batch, train_dataset  # noqa: E402
from study_common import image_ext  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--data-root", default=str(ROOT / "data" / "synthetic_kitti"))
    ap.add_argument("--img-ext", default=None, help="jpg | png (default: what the data root's synth_config.txt says, else jpg)")
    ap.add_argument("--size", default="96x320")
    ap.add_argument("--batch", type=int, default=4)
    ap.add_argument("--channels-last", action="store_true")
    args = ap.parse_args()

    warnings.simplefilter("ignore")
    sys.path.insert(0, str(MD2_BENCH.parent))
    import md2_compat
    import torch

    from depthbins.discretization import ContinuousHead
    from depthbins.losses import SelfSupervisedObjective
    from depthbins.model import DepthPoseModel
    from depthbins.networks import DepthNet, PoseNet
    from depthbins.networks.monodepth2_weights import FILES, load_monodepth2

    md2 = md2_compat.load()
    torch.manual_seed(0)
    root, (H, W) = Path(args.data_root), (int(v) for v in args.size.split("x"))
    ext = image_ext(root, args.img_ext)
    md2_part = {"encoder.pth": "encoder", "depth.pth": "depth", "pose_encoder.pth": "pose_encoder", "pose.pth": "pose"}
    with tempfile.TemporaryDirectory(prefix="md2step_") as tmp:
        opt, trainer = build_trainer(md2, root, H, W, args.batch, 1e-4, ext, "m", tmp)
        inputs = next(iter(torch.utils.data.DataLoader(train_dataset(md2, root, opt, ext), args.batch, shuffle=True)))
        for name in FILES:
            torch.save(trainer.models[md2_part[name]].state_dict(), f"{tmp}/{name}")
        model = DepthPoseModel(DepthNet(ContinuousHead, pretrained=False), PoseNet(pretrained=False), SelfSupervisedObjective(), channels_last=args.channels_last)
        load_monodepth2(model, tmp)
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
        theirs, ours = trainer.models[md2_part[name]], getattr(getattr(model, net), part)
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


if __name__ == "__main__":
    main()
