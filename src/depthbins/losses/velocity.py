"""The velocity loss: the pose network's translations held to the distances the vehicle moved.

``L_v = mean over images and sources of | ‖t̂_{0→s}‖ − ‖t_{0→s}‖ |`` (PackNet-SfM's weak velocity
supervision, Guizilini et al., CVPR 2020, Sec. 3.3), where ``t̂`` is the translation of the
predicted target → source transform and ``‖t‖`` the metres between the two camera centres
(:mod:`depthbins.data.motion`). A transform's translation is the target's camera centre seen from
the source camera, so its length is the distance between the two centres whatever the rotation.
The photometric loss ties the depth's scale to the poses', so holding the poses to metres makes
the depth metric. The stereo source (a fixed transform) is not a pose prediction and is not held.
"""

from __future__ import annotations

import torch
from torch import Tensor


def velocity_loss(T: Tensor, distance: Tensor) -> Tensor:
    """Args:
    T: ``(B, S, 4, 4)`` predicted target → source transforms (the temporal sources).
    distance: ``(B, S)`` metres between the target's and each source's camera centre.

    Returns the scalar ``mean |‖T[..., :3, 3]‖ − distance|``.
    """
    if T.dim() != 4 or T.shape[-2:] != (4, 4) or distance.shape != T.shape[:2]:
        raise ValueError(f"velocity_loss: T must be (B, S, 4, 4) and distance (B, S), got {tuple(T.shape)} and {tuple(distance.shape)}")
    return (torch.linalg.vector_norm(T[..., :3, 3], dim=-1) - distance.to(T.dtype)).abs().mean()
