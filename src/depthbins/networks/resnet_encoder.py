"""ResNet encoder with n-image input (torchvision backbone, Monodepth2 conventions).

- Input normalisation is Monodepth2's ``(x − 0.45) / 0.225`` (not ImageNet's mean/std).
- For ``num_input_images > 1`` (the pose encoder) conv1 takes ``3n`` channels; with ImageNet weights
  its kernel is the pretrained one repeated n times along the input channels and divided by n.
- ImageNet weights come through torchvision's weights API (``IMAGENET1K_V1``, the weights
  Monodepth2 used). If they cannot be downloaded, :class:`PretrainedWeightsUnavailable` says where
  to put the file, or how to start without them.
- Parameters are named ``encoder.*`` (the torchvision ResNet, ``fc`` included) as in Monodepth2's
  ``encoder.pth``, so the released weights load with ``load_state_dict``.
"""

from __future__ import annotations

import os

import torch
import torch.nn as nn
import torchvision
from torch import Tensor

_RESNETS = {
    18: (torchvision.models.resnet18, torchvision.models.ResNet18_Weights.IMAGENET1K_V1),
    34: (torchvision.models.resnet34, torchvision.models.ResNet34_Weights.IMAGENET1K_V1),
    50: (torchvision.models.resnet50, torchvision.models.ResNet50_Weights.IMAGENET1K_V1),
}


class PretrainedWeightsUnavailable(RuntimeError):
    """ImageNet weights were asked for but could not be loaded."""


def load_imagenet_state_dict(num_layers: int, weights_path: str | None = None) -> dict[str, Tensor]:
    """ImageNet state dict of a torchvision ResNet, from ``weights_path`` or torchvision's cache/download."""
    _, weights = _RESNETS[num_layers]
    if weights_path:
        if not os.path.isfile(weights_path):
            raise PretrainedWeightsUnavailable(f"model.weights_path={weights_path!r} does not exist")
        return torch.load(weights_path, map_location="cpu", weights_only=True)
    try:
        return weights.get_state_dict(progress=True, check_hash=False)
    except Exception as err:  # urllib/ssl/socket errors differ per platform; all mean "not available"
        file_name = os.path.basename(weights.url)
        target = os.path.join(torch.hub.get_dir(), "checkpoints", file_name)
        raise PretrainedWeightsUnavailable(
            f"Could not download the ImageNet weights for ResNet-{num_layers} ({weights.url}): {err}.\n"
            f"Either place the file at {target} (torchvision's cache; TORCH_HOME moves it), "
            f"or pass model.weights_path=<file>, or train from scratch with model.pretrained=false."
        ) from err


class ResnetEncoder(nn.Module):
    """ResNet-{18,34,50} features at 5 resolutions.

    Args:
        num_layers: 18, 34 or 50.
        pretrained: initialise from ImageNet.
        num_input_images: images concatenated along channels (1 for depth, 2 for pose).
        weights_path: optional local ImageNet state dict (skips the download).

    Shapes: ``forward(x (B, 3n, H, W))`` → list of 5 tensors, channels ``num_ch_enc``, at
    ``H/2, H/4, H/8, H/16, H/32``.
    """

    def __init__(self, num_layers: int = 18, pretrained: bool = True, num_input_images: int = 1, weights_path: str | None = None):
        super().__init__()
        if num_layers not in _RESNETS:
            raise ValueError(f"model.num_layers must be one of {sorted(_RESNETS)}, got {num_layers!r}")
        if num_input_images < 1:
            raise ValueError(f"num_input_images must be >= 1, got {num_input_images}")
        builder, _ = _RESNETS[num_layers]
        self.encoder = builder(weights=None)
        self.num_input_images = num_input_images
        if num_input_images > 1:
            self.encoder.conv1 = nn.Conv2d(3 * num_input_images, 64, kernel_size=7, stride=2, padding=3, bias=False)
            nn.init.kaiming_normal_(self.encoder.conv1.weight, mode="fan_out", nonlinearity="relu")
        if pretrained:
            state = load_imagenet_state_dict(num_layers, weights_path)
            if num_input_images > 1:
                state = dict(state)
                state["conv1.weight"] = torch.cat([state["conv1.weight"]] * num_input_images, 1) / num_input_images
            self.encoder.load_state_dict(state)
        # The classifier is never used; it is kept so the state dict is Monodepth2's encoder.pth, and
        # frozen so DDP does not wait for gradients that never come.
        self.encoder.fc.requires_grad_(False)
        self.num_ch_enc = [64, 64, 128, 256, 512] if num_layers < 50 else [64, 256, 512, 1024, 2048]

    def forward(self, x: Tensor) -> list[Tensor]:
        if x.dim() != 4 or x.shape[1] != 3 * self.num_input_images:
            raise ValueError(f"expected (B, {3 * self.num_input_images}, H, W) input, got {tuple(x.shape)}")
        e = self.encoder
        x = (x - 0.45) / 0.225
        f0 = e.relu(e.bn1(e.conv1(x)))
        f1 = e.layer1(e.maxpool(f0))
        f2 = e.layer2(f1)
        f3 = e.layer3(f2)
        f4 = e.layer4(f3)
        return [f0, f1, f2, f3, f4]
