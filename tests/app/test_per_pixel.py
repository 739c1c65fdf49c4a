"""A new estimator through the existing jobs: the per-pixel-bins head (four files: its module, the
registry, its config, the docs) trains with ``depthbins-train``, is evaluated with its volume's
uncertainty by ``depthbins-eval`` and exported by ``depthbins-export``. It runs with the 1×1 logits
convolution (``discretization.logits_kernel=1``), so the jobs are seen to rebuild a head's option from
the checkpoint: a 3×3 head could not load its weights."""

from __future__ import annotations

import json

import pytest
import torch

from tests.app import warm
from tests.app.helpers import BIN, data_args, env, train

pytestmark = pytest.mark.slow


def test_the_per_pixel_head_with_1x1_logits_trains_evaluates_with_its_uncertainty_and_exports(kitti_tree, tmp_path):
    run = tmp_path / "run"
    out = train(*data_args(kitti_tree), "debug=fast", "discretization=per_pixel", "bins=8", "discretization.logits_kernel=1", "test=false", f"hydra.run.dir={run}")
    assert out.returncode == 0, out.stderr[-3000:]
    ckpt = run / "checkpoints" / "last.ckpt"
    state = torch.load(ckpt, map_location="cpu", weights_only=True)["state_dict"]
    assert any(k.endswith("widths.conv.weight") for k in state) and state["model.depth_net.decoder.decoder.10.widths.conv.weight"].shape[0] == 8
    assert state["model.depth_net.decoder.decoder.10.prob.logits.conv.weight"].shape[-2:] == (1, 1)
    scored = warm.run([str(BIN / "depthbins-eval"), f"ckpt_path={ckpt}"], env=env(), timeout=300)
    assert scored.returncode == 0, scored.stderr[-2000:]
    metrics = json.loads((ckpt.parent / "last.eval" / "metrics.json").read_text())["metrics"]
    assert {f"test/ause_abs_rel/{s}" for s in ("entropy", "std", "depth_std")} <= metrics.keys() and metrics["test/abs_rel"] > 0
    exported = tmp_path / "per_pixel.pt"
    done = warm.run([str(BIN / "depthbins-export"), f"ckpt_path={ckpt}", "format=torchscript", f"output={exported}"], env=env(), timeout=300)
    assert done.returncode == 0, done.stderr[-2000:]
    with torch.no_grad():
        disp, prob, bins = torch.jit.load(str(exported))(torch.rand(1, 3, 64, 192))
    assert disp.shape == (1, 1, 64, 192) and prob.shape == bins.shape == (1, 8, 64, 192)
    torch.testing.assert_close(disp, (prob * bins).sum(1, keepdim=True), rtol=1e-5, atol=1e-6)
