"""Mixed precision: under bf16 autocast the heads, the pose transforms and the objective stay in
float32, so the disparity moves by bf16 round-off of the features only (< 1e-3 relative), not by a
bf16 soft-argmax."""

from __future__ import annotations

import functools

import pytest
import torch

import depthbins.precision as precision
from depthbins.discretization import AdaptiveBinsHead, ContinuousHead, UniformHead
from depthbins.geometry import DEFAULT_NORMALISED_K, scale_intrinsics
from depthbins.losses import SelfSupervisedObjective
from depthbins.model import DepthPoseModel
from depthbins.networks import DepthNet, PoseNet

HEADS = {
    "continuous": ContinuousHead,
    "ud-128": functools.partial(UniformHead, num_bins=128),
    "addv-128": functools.partial(AdaptiveBinsHead, num_bins=128, temperature=0.5),
}


def _relative_change(head, islands: bool, monkeypatch) -> float:
    if not islands:
        monkeypatch.setattr(precision, "_autocast_on", lambda device: False)
    torch.manual_seed(0)
    net = DepthNet(head, pretrained=False).eval()
    x = torch.rand(2, 3, 64, 192)
    with torch.no_grad():
        ref = net(x, scales=(0,))[0]
        with torch.autocast("cpu", dtype=torch.bfloat16):
            amp = net(x, scales=(0,))[0]
    if islands:
        assert amp.disp.dtype == torch.float32 and (amp.bins is None or amp.bins.dtype == torch.float32)
    return float(((amp.disp.float() - ref.disp).abs() / ref.disp.abs()).max())


@pytest.mark.parametrize("name", sorted(HEADS))
def test_bf16_autocast_changes_the_disparity_by_less_than_1e_3(name, monkeypatch):
    assert _relative_change(HEADS[name], True, monkeypatch) < 1e-3


def test_without_the_float32_islands_bf16_would_move_it_more(monkeypatch):
    """The control: the same network with the heads in bf16 moves the disparity by more than 1e-3."""
    assert _relative_change(HEADS["addv-128"], False, monkeypatch) > 1e-3


@pytest.mark.parametrize("name", ["continuous", "addv-128"])
def test_a_training_step_under_bf16_keeps_the_loss_and_poses_in_float32(name):
    torch.manual_seed(0)
    B, H, W = 2, 64, 192
    model = DepthPoseModel(DepthNet(HEADS[name], pretrained=False), PoseNet(pretrained=False), SelfSupervisedObjective(), channels_last=True)
    Ks, _ = scale_intrinsics(DEFAULT_NORMALISED_K, W, H, 4)
    K = [torch.from_numpy(k)[None].repeat(B, 1, 1) for k in Ks]
    frames = torch.rand(B, 3, 3, H, W)
    target = [torch.nn.functional.interpolate(frames[:, 0], scale_factor=1 / 2**s, mode="area") if s else frames[:, 0] for s in range(4)]
    with torch.autocast("cpu", dtype=torch.bfloat16):
        out = model(target, [frames[:, 1:]], K, frames[:, 0], frames[:, 1:])
    assert out.losses.loss.dtype == torch.float32 and out.T.dtype == torch.float32
    assert all(h.disp.dtype == torch.float32 for h in out.heads.values())
    out.losses.loss.backward()
    grads = [p.grad for p in model.parameters() if p.grad is not None]
    assert grads and all(torch.isfinite(g).all() for g in grads)


@pytest.mark.slow
def test_the_gpu_benchmark_runs_on_the_cpu(tmp_path):
    """bench/gpu.py is for a CUDA machine; its CPU smoke run checks the script itself."""
    import json
    import subprocess
    import sys
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    out = subprocess.run([sys.executable, str(root / "bench" / "gpu.py"), "--device", "cpu", "--batch", "1", "--size", "64x192", "--steps", "1", "--warmup", "1",
                          "--configs", "continuous", "addv-32", "--layouts", "channels_last", "--json", str(tmp_path / "rows.json")], capture_output=True, text=True, timeout=600, cwd=root)
    assert out.returncode == 0, out.stderr[-2000:]
    rows = json.loads((tmp_path / "rows.json").read_text())
    assert len(rows) == 4 and {r["precision"] for r in rows} == {"32-true", "bf16-mixed"}
    assert all(r["samples_per_s"] > 0 for r in rows)
    bf16 = [r for r in rows if r["precision"] == "bf16-mixed" and r["config"] == "addv-32"]
    fp32 = [r for r in rows if r["precision"] == "32-true" and r["config"] == "addv-32"]
    assert all(abs(a["first_loss"] - b["first_loss"]) / b["first_loss"] < 1e-2 for a, b in zip(bf16, fp32))
    assert "samples/s" in out.stdout
