"""One training step of depthbins against one step of Monodepth2's own ``Trainer.process_batch`` on
the same batch (Monodepth2's ``KITTIRAWDataset``) and the same weights (Monodepth2's, loaded into
depthbins' networks with ``load_monodepth2``), the same tie-breaking noise: the loss, the scale-0
disparity, the two poses and every parameter's gradient, relative difference per tensor (lines over
1e-3 are printed). ``--channels-last`` runs depthbins' networks channels-last, as the job does.

    MONODEPTH2_DIR=/tmp/monodepth2 python bench/monodepth2_step_check.py --data-root /tmp/synth_b [--channels-last]
"""
import argparse, os, sys, tempfile, contextlib, io, torch, warnings
warnings.simplefilter("ignore")
ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, os.environ.get("MONODEPTH2_BENCH_DIR", os.path.join(ROOT, "..", "shared", "monodepth2-bench"))); sys.path.insert(0, os.path.join(ROOT, "src"))
ap = argparse.ArgumentParser()
ap.add_argument("--data-root", default=os.path.join(ROOT, "data", "synthetic_kitti"))
ap.add_argument("--size", default="96x320")
ap.add_argument("--batch", type=int, default=4)
ap.add_argument("--png", action="store_true", help="the data root holds PNGs")
ap.add_argument("--channels-last", action="store_true")
args = ap.parse_args()
import md2_compat
md2 = md2_compat.load()
from pathlib import Path
from depthbins.discretization import ContinuousHead
from depthbins.losses import SelfSupervisedObjective
from depthbins.model import DepthPoseModel
from depthbins.networks import DepthNet, PoseNet
from depthbins.networks.monodepth2_weights import load_monodepth2
torch.manual_seed(0)
root = args.data_root; H, W = (int(v) for v in args.size.split("x")); B = args.batch
tmp = tempfile.mkdtemp()
opt = md2.options.MonodepthOptions().parser.parse_args(["--no_cuda", "--height", str(H), "--width", str(W), "--batch_size", str(B), "--weights_init", "scratch",
      "--num_workers", "0", "--log_dir", tmp, "--data_path", root, "--model_name", "md2"] + (["--png"] if args.png else []))
with contextlib.redirect_stdout(io.StringIO()):
    trainer = md2.trainer.Trainer(opt)
lines = [l for l in (Path(root) / "splits" / "train_files.txt").read_text().split("\n") if l.strip()]
ds = md2.datasets.KITTIRAWDataset(root, lines, H, W, opt.frame_ids, 4, is_train=True, img_ext=".png" if args.png else ".jpg"); ds.load_depth = False
inputs = next(iter(torch.utils.data.DataLoader(ds, B, shuffle=True)))
for name, m in [("encoder.pth", trainer.models["encoder"]), ("depth.pth", trainer.models["depth"]), ("pose_encoder.pth", trainer.models["pose_encoder"]), ("pose.pth", trainer.models["pose"])]:
    torch.save(m.state_dict(), f"{tmp}/{name}")
model = DepthPoseModel(DepthNet(ContinuousHead, pretrained=False), PoseNet(pretrained=False), SelfSupervisedObjective(), channels_last=args.channels_last)
load_monodepth2(model, tmp)
trainer.set_train(); model.train()
torch.manual_seed(5)
outputs, losses = trainer.process_batch(inputs)
losses["loss"].backward()
torch.manual_seed(5)
target = [inputs[("color", 0, s)] for s in range(4)]
sources = [torch.stack([inputs[("color", f, 0)] for f in (-1, 1)], 1)]
K = [inputs[("K", s)] for s in range(4)]
out = model(target, sources, K, inputs[("color_aug", 0, 0)], torch.stack([inputs[("color_aug", f, 0)] for f in (-1, 1)], 1))
out.loss = out.losses.loss; out.loss.backward()
print("loss md2", float(losses["loss"]), "depthbins", float(out.loss))
print("disp0 max diff", float((outputs[("disp", 0)] - out.heads[0].disp).abs().max()))
for f in (-1, 1):
    i = [-1, 1].index(f)
    print("T", f, float((outputs[("cam_T_cam", 0, f)] - out.T[:, i]).abs().max()))
pairs = [(trainer.models["encoder"], model.depth_net.encoder.encoder if hasattr(model.depth_net.encoder, "encoder") else model.depth_net.encoder, "depth enc"),
         (trainer.models["depth"], model.depth_net.decoder, "depth dec"), (trainer.models["pose_encoder"], model.pose_net.encoder, "pose enc"), (trainer.models["pose"], model.pose_net.decoder, "pose dec")]
for a, b, name in pairs:
    ga = {n: p.grad for n, p in a.named_parameters()}
    worst = 0; cnt = 0
    for (n1, p1), (n2, p2) in zip(a.named_parameters(), b.named_parameters()):
        if p1.grad is None or p2.grad is None:
            print(name, n1, "grad None", p1.grad is None, p2.grad is None); continue
        rel = float((p1.grad - p2.grad).norm() / (p1.grad.norm() + 1e-20))
        if rel > 1e-3: cnt += 1; print(name, n1, n2, f"rel {rel:.3g}  |g| {float(p1.grad.norm()):.3g} vs {float(p2.grad.norm()):.3g}")
        worst = max(worst, rel)
    print(name, "worst rel grad diff", worst, "n>1e-3:", cnt)
