"""The velocity loss: the pose network's translations held to the distances the vehicle moved.

``L_v = mean over images and sources of | ‖t̂_{0→s}‖ − ‖t_{0→s}‖ |`` (PackNet-SfM's weak velocity
supervision, Guizilini et al., CVPR 2020, Sec. 3.3), where ``t̂`` is the translation of the
predicted target → source transform and ``‖t‖`` the metres between the two camera centres
(:mod:`depthbins.data.motion`). A transform's translation is the target's camera centre seen from
the source camera, so its length is the distance between the two centres whatever the rotation.
The photometric loss ties the depth's scale to the poses', so holding the poses to metres makes
the depth metric. The stereo source (a fixed transform) is not a pose prediction and is not held.

**Two readings of "the network's translation"** (``loss.velocity_scale``):

- ``network`` (PackNet's literal loss): ``t̂`` in the network's own units, which must become metres.
  From scratch the depth network's global scale barely moves at Adam's 1e-4, so either the
  translations stay far from metres or the depth stops learning; it suits long schedules, where
  the scale can drift.
- ``tracked`` (the default of ``supervision=mv``): one scalar ``s`` turns the network's units into
  metres, ``s = Σ‖t‖ / Σ‖t̂‖`` over the training batches (an exponential moving average of its
  log, :class:`MotionScale`); ``L_v = mean |‖t̂‖ − ‖t‖ / s|`` with ``s`` held fixed, in the
  network's units, holds the translations proportional to the recorded distances (one scale for
  every frame pair), and the metric depth is ``s · D``. The logged ``velocity`` is the error in
  metres, ``s · L_v``. The scale is in the checkpoint; evaluation and prediction multiply by it.
  PackNet's weight 0.05 is not PackNet's balance here: the photometric loss's gradient per network
  unit of translation is ``s`` times its gradient per metre, so ``supervision=mv`` weights it 0.5.

``docs/metric_depth.md`` has the measurements behind both readings, the weight, and why the term is
not written in metres.
"""

from __future__ import annotations

import math

import torch
import torch.nn as nn
from torch import Tensor

SCALES = ("network", "tracked")


def velocity_loss(T: Tensor, distance: Tensor, scale: float | Tensor = 1.0) -> Tensor:
    """PackNet-SfM's weak velocity supervision: the pose network's translation held to the distance travelled.

    Args:
        T: ``(B, S, 4, 4)`` predicted target → source transforms (the temporal sources).
        distance: ``(B, S)`` metres between the target's and each source's camera centre.
        scale: metres per network unit (1: the network's units are metres, PackNet's reading).

    Returns the scalar ``mean |‖T[..., :3, 3]‖ − distance / scale|`` (network units).
    """
    if T.dim() != 4 or T.shape[-2:] != (4, 4) or distance.shape != T.shape[:2]:
        raise ValueError(f"velocity_loss: T must be (B, S, 4, 4) and distance (B, S), got {tuple(T.shape)} and {tuple(distance.shape)}")
    return (torch.linalg.vector_norm(T[..., :3, 3], dim=-1) - distance.to(T.dtype) / scale).abs().mean()


class MotionScale(nn.Module):
    """Metres per network unit: ``log s ← m log s + (1 − m) log(Σ‖t‖ / Σ‖t̂‖)`` per training batch
    (the first batch sets it), ``m = momentum``, which the training's L_v reads; and at the end of
    every validation, ``s = Σ‖t‖ / Σ‖t̂‖`` over all its frame pairs (:meth:`observe`, :meth:`settle`):
    the scale of the weights as they are, without the moving average's lag while the network's
    units still drift — what the checkpoint, the test and predictions use. A buffer, so it is saved
    in checkpoints and restored on resume. Under DDP the validation sums are reduced over ranks;
    each rank's moving average follows its own batches."""

    def __init__(self, momentum: float = 0.9):
        super().__init__()
        if not 0.0 <= momentum < 1.0:
            raise ValueError(f"loss.velocity_momentum must lie in [0, 1), got {momentum}")
        self.momentum = float(momentum)
        self.register_buffer("log_scale", torch.zeros((), dtype=torch.float64))
        self.register_buffer("updates", torch.zeros((), dtype=torch.int64))

    @property
    def scale(self) -> float:
        return math.exp(float(self.log_scale))

    @torch.no_grad()
    def update(self, lengths: Tensor, distance: Tensor) -> None:
        """One training batch: ``lengths (B, S)`` the predicted translations' norms, ``distance (B, S)`` metres."""
        ratio = distance.double().sum() / lengths.double().sum().clamp_min(1e-12)
        if not bool(torch.isfinite(ratio)) or ratio <= 0:
            return
        m = self.momentum if int(self.updates) else 0.0
        self.log_scale.mul_(m).add_((1 - m) * ratio.log().to(self.log_scale.device))
        self.updates += 1

    @torch.no_grad()
    def observe(self, lengths: Tensor, distance: Tensor) -> None:
        """Add a validation batch's pairs to the sums :meth:`settle` divides."""
        sums = torch.stack([distance.double().sum(), lengths.double().sum()]).cpu()
        self._sums = sums if getattr(self, "_sums", None) is None else self._sums + sums

    @torch.no_grad()
    def settle(self) -> float | None:
        """Set the scale from the pairs observed since the last call (``None`` and unchanged without any)."""
        sums, self._sums = getattr(self, "_sums", None), None
        if sums is None:
            return None
        if torch.distributed.is_available() and torch.distributed.is_initialized():
            sums = sums.to(self.log_scale.device)
            torch.distributed.all_reduce(sums)
        distance, length = float(sums[0]), float(sums[1])
        if not (distance > 0 and length > 0 and math.isfinite(distance / length)):
            return None
        self.log_scale.fill_(math.log(distance / length))
        self.updates += 1
        return self.scale
