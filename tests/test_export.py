"""Exports appear under their name only complete and verified: a full disk or a failed check leaves
no file (or the earlier one) and no temporary; an output folder that cannot take a file is refused
before any work (issue 35 §4)."""

from __future__ import annotations

import errno
import os

import pytest
import torch

from depthbins.app import export as export_module
from depthbins.discretization import AdaptiveBinsHead
from depthbins.files import WriteError
from depthbins.networks.depth_net import DepthNet
from tests.app import warm
from tests.app.helpers import BIN, env


@pytest.fixture(scope="module")
def net():
    torch.manual_seed(0)
    return DepthNet(AdaptiveBinsHead, pretrained=False).eval()


def _fill_disk_after(monkeypatch, limit: int):
    """Writes through ``depthbins.files`` fail with ENOSPC after ``limit`` bytes, as a full disk does."""
    real_fdopen = os.fdopen

    class Full:
        def __init__(self, f):
            self.f = f

        def write(self, data):
            self.f.write(data[:limit])
            raise OSError(errno.ENOSPC, "No space left on device")

        def __getattr__(self, name):
            return getattr(self.f, name)

        def __enter__(self):
            return self

        def __exit__(self, *exc):
            self.f.close()

    monkeypatch.setattr("depthbins.files.os.fdopen", lambda fd, mode: Full(real_fdopen(fd, mode)))


def _leftovers(folder):
    return sorted(p.name for p in folder.iterdir() if p.name.startswith("."))


@pytest.mark.parametrize("earlier", [False, True], ids=["new", "over_an_earlier_export"])
def test_a_full_disk_leaves_no_broken_torchscript_and_keeps_the_earlier_one(net, tmp_path, monkeypatch, earlier):
    path = tmp_path / "m.pt"
    if earlier:
        path.write_bytes(b"the good earlier export")
    _fill_disk_after(monkeypatch, 1000)
    with pytest.raises(WriteError, match=r"no space left on the device for .*m\.pt"):
        export_module.export_torchscript(net, path, 64, 192)
    assert (path.read_bytes() == b"the good earlier export") if earlier else not path.exists()
    assert _leftovers(tmp_path) == []


def test_a_torchscript_export_is_loaded_back_before_it_takes_its_name(net, tmp_path, monkeypatch):
    seen = []
    real_load = torch.jit.load

    def load(name, *a, **k):
        seen.append(name)
        return real_load(name, *a, **k)

    monkeypatch.setattr(torch.jit, "load", load)
    path = export_module.export_torchscript(net, tmp_path / "m.pt", 64, 192)
    assert path.is_file() and len(seen) == 1 and seen[0] != str(path) and ".m.pt." in seen[0]  # the temporary, not the final name
    assert _leftovers(tmp_path) == []


def test_an_onnx_export_that_fails_its_check_keeps_the_earlier_file(net, tmp_path, monkeypatch):
    pytest.importorskip("onnxruntime")
    path = tmp_path / "m.onnx"
    path.write_bytes(b"the good earlier export")

    def disagree(*args, **kwargs):
        raise AssertionError(f"{args[1]}: onnxruntime differs from the eager model")

    monkeypatch.setattr(export_module, "check_onnx", disagree)
    with pytest.raises(AssertionError, match="differs"):
        export_module.export_onnx(net, path, 64, 192)
    assert path.read_bytes() == b"the good earlier export" and _leftovers(tmp_path) == []


def test_an_output_folder_that_cannot_take_a_file_is_refused_before_the_checkpoint_is_read(tmp_path):
    blocker = tmp_path / "a_file"
    blocker.write_text("not a folder")
    out = warm.run([str(BIN / "depthbins-export"), f"ckpt_path={tmp_path / 'absent.ckpt'}", f"output={blocker / 'm.onnx'}"], env=env(), timeout=120)
    assert out.returncode == 1
    assert f"{blocker / 'm.onnx'}" in out.stderr and "does not exist" not in out.stderr, out.stderr[-1500:]


@pytest.mark.parametrize("strategy", ["continuous", "addv"])
def test_a_decoder_that_predicts_sigma_exports_it_last_equal_to_the_eager_sigma(strategy, tmp_path):
    from depthbins.stack import build_model

    net = build_model([f"discretization={strategy}", "bins=8", "trained_uncertainty=log", "data.height=64", "data.width=192"]).depth_net.eval()
    for conv in net.decoder.decoder[10 + len(net.decoder.scales):]:  # the σ convolutions, zero at the start: σ ≢ 1
        torch.nn.init.normal_(conv.conv.weight, std=0.1)
    module = export_module.ExportableDepthNet(net, uncertainty=True)
    want = (["disp", "sigma"] if strategy == "continuous" else ["disp", "prob", "bins", "entropy", "std", "sigma"])
    assert module.output_names() == want
    image = torch.rand(2, 3, 64, 192)
    with torch.no_grad():
        sigma = net(image, scales=(0,))[0].sigma
    assert sigma.std() > 0
    torch.testing.assert_close(module(image)[-1], sigma)
    path, errors = export_module.export_onnx(net, tmp_path / "model.onnx", 64, 192)
    assert list(errors) == want and max(errors.values()) <= 1e-4
    traced = torch.jit.load(str(export_module.export_torchscript(net, tmp_path / "model.pt", 64, 192)))
    torch.testing.assert_close(traced(image)[-1], sigma, atol=1e-5, rtol=1e-4)
