"""Edge-aware smoothness on mean-normalised disparity (paper Eq. 3), as Monodepth2's ``get_smooth_loss``."""

from __future__ import annotations

import torch
from torch import Tensor


def mean_normalise(disp: Tensor, eps: float = 1e-7) -> Tensor:
    """``d* = d / mean(d)`` per image; ``(B, 1, H, W)`` → same shape."""
    return disp / (disp.mean(2, True).mean(3, True) + eps)


def edge_aware_smoothness(disp: Tensor, image: Tensor) -> Tensor:
    """``mean|∂x d|·exp(−|∂x I|) + mean|∂y d|·exp(−|∂y I|)`` (scalar).

    Args:
        disp: ``(B, 1, H, W)`` disparity — pass the *mean-normalised* disparity for Eq. 3.
        image: ``(B, 3, H, W)`` colour image at the same resolution; its gradients are averaged
            over channels.
    """
    if disp.shape[-2:] != image.shape[-2:]:
        raise ValueError(f"disp {tuple(disp.shape)} and image {tuple(image.shape)} differ in size")
    grad_disp_x = (disp[:, :, :, :-1] - disp[:, :, :, 1:]).abs()
    grad_disp_y = (disp[:, :, :-1, :] - disp[:, :, 1:, :]).abs()
    grad_img_x = (image[:, :, :, :-1] - image[:, :, :, 1:]).abs().mean(1, keepdim=True)
    grad_img_y = (image[:, :, :-1, :] - image[:, :, 1:, :]).abs().mean(1, keepdim=True)
    return (grad_disp_x * torch.exp(-grad_img_x)).mean() + (grad_disp_y * torch.exp(-grad_img_y)).mean()
