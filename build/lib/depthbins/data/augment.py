"""Colour jitter applied batched on the training device (kornia), one draw per sample for all frames.

Monodepth2 jitters every frame and scale on the CPU in the workers (and the native image, which it
then discards). Here only the images the networks see (scale 0 of every frame) are jittered, on the
device, after the batch is transferred; the losses use the un-augmented images, as Monodepth2.
"""

from __future__ import annotations

import kornia.augmentation as KA
import torch
import torch.nn as nn
from torch import Tensor


class FrameColorJitter(nn.Module):
    """Brightness, contrast, saturation ±0.2, hue ±0.1, with probability ``p`` (0.5) per sample.

    ``forward(frames (B, F, 3, H, W))`` returns the jittered frames; all ``F`` frames of a sample get
    the same parameters.
    """

    def __init__(self, brightness: float = 0.2, contrast: float = 0.2, saturation: float = 0.2, hue: float = 0.1, p: float = 0.5):
        super().__init__()
        self.jitter = KA.ColorJitter(brightness, contrast, saturation, hue, p=p)

    def forward(self, frames: Tensor) -> Tensor:
        B, F = frames.shape[:2]
        params = self.jitter.forward_parameters(torch.Size((B, *frames.shape[2:])))
        if not bool(params["batch_prob"].any()):
            return frames
        # repeat each sample's draw for its F frames: (B, …) → (B·F, …)
        repeated = {k: (v.repeat_interleave(F, 0) if k not in ("order", "forward_input_shape") else v) for k, v in params.items()}
        repeated["forward_input_shape"] = torch.tensor([B * F, *frames.shape[2:]])
        out = self.jitter(frames.reshape(B * F, *frames.shape[2:]), params=repeated)
        return out.view_as(frames)
