"""Networks: encoder normalisation and multi-image input, decoder/pose shapes, Monodepth2 parameter names."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import torch

from depthbins.discretization import ContinuousHead
from depthbins.networks import DepthNet, PoseNet, PretrainedWeightsUnavailable, ResnetEncoder
from depthbins.networks import resnet_encoder

REFERENCE = Path(__file__).resolve().parents[2] / "shared" / "reference" / "monodepth2-state-dicts.json"


def _reference():
    if not REFERENCE.exists():
        pytest.skip(f"{REFERENCE} not present")
    return json.loads(REFERENCE.read_text())["files"]


def test_parameter_names_and_shapes_match_released_monodepth2_weights():
    files = _reference()
    depth = DepthNet(ContinuousHead, pretrained=False)
    pose = PoseNet(pretrained=False)
    pairs = {
        "encoder.pth": depth.encoder,
        "depth.pth": depth.decoder,
        "pose_encoder.pth": pose.encoder,
        "pose.pth": pose.decoder,
    }
    for name, module in pairs.items():
        ours = {k: list(v.shape) for k, v in module.state_dict().items()}
        assert ours == files[name], name
        state = {k: torch.randn(v) if v else torch.tensor(0) for k, v in files[name].items()}
        module.load_state_dict(state)  # strict


def test_encoder_normalisation_is_monodepth2s():
    enc = ResnetEncoder(18, pretrained=False).eval()
    x = torch.rand(1, 3, 64, 96)
    with torch.no_grad():
        feats = enc(x)
        e = enc.encoder
        expected = e.relu(e.bn1(e.conv1((x - 0.45) / 0.225)))
    torch.testing.assert_close(feats[0], expected)
    assert [f.shape[1] for f in feats] == [64, 64, 128, 256, 512]
    assert [f.shape[-1] for f in feats] == [48, 24, 12, 6, 3]


def test_multi_image_conv1_from_pretrained_is_repeated_and_divided(monkeypatch):
    base = torchvision_state = ResnetEncoder(18, pretrained=False).encoder.state_dict()
    monkeypatch.setattr(resnet_encoder, "load_imagenet_state_dict", lambda n, p=None: dict(torchvision_state))
    enc = ResnetEncoder(18, pretrained=True, num_input_images=2)
    w = enc.encoder.conv1.weight
    assert w.shape == (64, 6, 7, 7)
    torch.testing.assert_close(w[:, :3], base["conv1.weight"] / 2)
    torch.testing.assert_close(w[:, 3:], base["conv1.weight"] / 2)


def test_missing_pretrained_weights_give_a_clear_error(monkeypatch, tmp_path):
    monkeypatch.setenv("TORCH_HOME", str(tmp_path))

    def fail(*args, **kwargs):
        raise OSError("network unreachable")

    monkeypatch.setattr(torch.hub, "load_state_dict_from_url", fail)
    with pytest.raises(PretrainedWeightsUnavailable) as info:
        ResnetEncoder(18, pretrained=True)
    msg = str(info.value)
    assert "resnet18-f37072fd.pth" in msg and str(tmp_path) in msg and "model.pretrained=false" in msg
    with pytest.raises(PretrainedWeightsUnavailable, match="does not exist"):
        ResnetEncoder(18, pretrained=True, weights_path=str(tmp_path / "nope.pth"))


def test_weights_path_loads_a_local_file(tmp_path):
    state = ResnetEncoder(18, pretrained=False).encoder.state_dict()
    torch.save(state, tmp_path / "r18.pth")
    enc = ResnetEncoder(18, pretrained=True, weights_path=str(tmp_path / "r18.pth"))
    torch.testing.assert_close(enc.encoder.conv1.weight, state["conv1.weight"])


def test_pose_net_order_and_inversion():
    pose = PoseNet(pretrained=False).eval()
    a, b = torch.rand(2, 3, 64, 96), torch.rand(2, 3, 64, 96)
    with torch.no_grad():
        aa, t = pose(a, b)
        assert aa.shape == (2, 1, 3) and t.shape == (2, 1, 3)
        T_fwd = pose.relative_pose(a, b, +1)  # pair (target, source)
        T_bwd = pose.relative_pose(a, b, -1)  # pair (source, target), inverted
        aa_ba, t_ba = pose(b, a)
    from depthbins.geometry import transformation_from_parameters

    torch.testing.assert_close(T_fwd, transformation_from_parameters(aa, t))
    torch.testing.assert_close(T_bwd, transformation_from_parameters(aa_ba, t_ba, invert=True))
    with pytest.raises(ValueError, match="offset 0"):
        pose.relative_pose(a, b, 0)


def test_encoder_rejects_wrong_channels_and_depth():
    with pytest.raises(ValueError, match="num_layers"):
        ResnetEncoder(20, pretrained=False)
    with pytest.raises(ValueError, match=r"\(B, 6, H, W\)"):
        ResnetEncoder(18, pretrained=False, num_input_images=2)(torch.rand(1, 3, 32, 32))


def test_monodepth2_weight_files_load_and_mismatches_are_reported(tmp_path):
    from depthbins.losses import SelfSupervisedObjective
    from depthbins.model import DepthPoseModel
    from depthbins.networks.monodepth2_weights import WeightsMismatch, load_monodepth2

    files = _reference()
    torch.manual_seed(3)
    for name, shapes in files.items():
        state = {k: (torch.randn(v) if v else torch.tensor(7)) for k, v in shapes.items()}
        if name == "encoder.pth":
            state.update(height=192, width=640, use_stereo=False)
        torch.save(state, tmp_path / name)
    model = DepthPoseModel(DepthNet(ContinuousHead, pretrained=False), PoseNet(pretrained=False), SelfSupervisedObjective())
    extra = load_monodepth2(model, tmp_path)
    assert extra == {"height": 192, "width": 640, "use_stereo": False}
    saved = torch.load(tmp_path / "depth.pth")
    torch.testing.assert_close(model.depth_net.decoder.decoder[10].conv.weight, saved["decoder.10.conv.weight"])
    torch.testing.assert_close(model.pose_net.decoder.net[3].bias, torch.load(tmp_path / "pose.pth")["net.3.bias"])
    # an ADDV model cannot take the continuous head's weights: every problem is named
    from depthbins.discretization import AdaptiveBinsHead

    addv = DepthPoseModel(DepthNet(AdaptiveBinsHead, pretrained=False), PoseNet(pretrained=False), SelfSupervisedObjective())
    with pytest.raises(WeightsMismatch, match=r"depth.pth does not fit DepthDecoder:\n  missing decoder.10.bins.conv.conv.bias\n(.|\n)*unexpected decoder.10.conv.weight"):
        load_monodepth2(addv, tmp_path)
    (tmp_path / "pose.pth").unlink()
    with pytest.raises(WeightsMismatch, match="pose.pth is missing"):
        load_monodepth2(model, tmp_path)


@pytest.mark.parametrize("strategy", ["continuous", "addv"])
def test_torchscript_export_equals_eager(strategy, tmp_path):
    from depthbins.discretization import AdaptiveBinsHead
    from depthbins.app.export import ExportableDepthNet, export_torchscript

    head = ContinuousHead if strategy == "continuous" else AdaptiveBinsHead
    net = DepthNet(head, pretrained=False).eval()
    path = export_torchscript(net, tmp_path / "depth.pt", 64, 192)
    loaded = torch.jit.load(str(path))
    x = torch.rand(2, 3, 64, 192)
    with torch.no_grad():
        eager = ExportableDepthNet(net)(x)
        traced = loaded(x)
    assert len(eager) == len(traced) == (1 if strategy == "continuous" else 3)
    for a, b in zip(eager, traced):
        torch.testing.assert_close(a, b, atol=1e-5, rtol=0)


def test_pose_translation_scale_multiplies_the_translation_only():
    """``model.pose_net.translation_scale``: the translation times the scale, the rotation as it is;
    a scale that is not positive is refused, naming the key."""
    torch.manual_seed(0)
    plain, scaled = PoseNet(pretrained=False).eval(), PoseNet(pretrained=False, translation_scale=3.0).eval()
    scaled.load_state_dict(plain.state_dict())
    a, b = torch.rand(1, 3, 64, 96), torch.rand(1, 3, 64, 96)
    with torch.no_grad():
        (r0, t0), (r1, t1) = plain(a, b), scaled(a, b)
    torch.testing.assert_close(r1, r0)
    torch.testing.assert_close(t1, 3.0 * t0)
    with pytest.raises(ValueError, match="translation_scale must be positive"):
        PoseNet(pretrained=False, translation_scale=0.0)
