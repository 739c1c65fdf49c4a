"""Mapping between the network's normalised disparity and metric depth."""

from __future__ import annotations

from dataclasses import dataclass

from torch import Tensor

#: Monodepth2's network depth range (metres) — ``disp = 0`` is ``NET_MAX_DEPTH``, ``disp = 1``
#: ``NET_MIN_DEPTH``. The default of the ``min_depth`` / ``max_depth`` config keys
#: (``conf/train.yaml``) and of :class:`~depthbins.networks.depth_net.DepthNet` — a run's range is owned by
#: its depth network (``DepthNet.depth_range``), which hands it to the heads and the objective.
#: Not the evaluation's 1e-3–80 m cap (:data:`depthbins.metrics.depth_errors.EVAL_MIN_DEPTH`).
NET_MIN_DEPTH = 0.1
NET_MAX_DEPTH = 100.0


@dataclass(frozen=True)
class DepthRange:
    """A network's depth range in metres, the one object that the depth network, the heads that
    place bins in metres (UD in depth, SID) and the objective share.

    ``to_depth(disp)`` → ``(scaled disparity, depth)`` (:func:`disp_to_depth`); ``to_disp(depth)``
    its inverse (:func:`depth_to_disp`). Raises ``ValueError`` unless ``0 < min_depth < max_depth``.
    """

    min_depth: float
    max_depth: float

    def __post_init__(self) -> None:
        lo, hi = float(self.min_depth), float(self.max_depth)
        if not 0 < lo < hi:
            raise ValueError(f"the depth range must satisfy 0 < min_depth < max_depth, got min_depth={self.min_depth}, max_depth={self.max_depth}")
        object.__setattr__(self, "min_depth", lo)
        object.__setattr__(self, "max_depth", hi)

    def to_depth(self, disp: Tensor) -> tuple[Tensor, Tensor]:
        return disp_to_depth(disp, self.min_depth, self.max_depth)

    def to_disp(self, depth):
        return depth_to_disp(depth, self.min_depth, self.max_depth)

    def check_agrees(self, min_depth: float | None, max_depth: float | None, where: str) -> None:
        """Raise ``ValueError`` when a second copy of the range (``where``: who holds it) disagrees."""
        for name, value in (("min_depth", min_depth), ("max_depth", max_depth)):
            if value is not None and float(value) != getattr(self, name):
                raise ValueError(f"{where} has {name}={value}, but the depth network's range is {self.min_depth}–{self.max_depth} m: "
                                 "the network owns the range (set min_depth / max_depth once, at the top of the config)")


#: Monodepth2's range as one object.
DEFAULT_DEPTH_RANGE = DepthRange(NET_MIN_DEPTH, NET_MAX_DEPTH)


def disp_to_depth(disp: Tensor, min_depth: float, max_depth: float) -> tuple[Tensor, Tensor]:
    """Normalised disparity in [0, 1] → (scaled disparity, depth), as Monodepth2.

    ``scaled = 1/max_depth + (1/min_depth − 1/max_depth) · disp`` and ``depth = 1/scaled``, so
    ``disp = 0`` gives ``max_depth`` and ``disp = 1`` gives ``min_depth``. The range has no default:
    a run's is its depth network's (:class:`DepthRange`, ``DepthNet.to_depth``).

    Example:
        >>> import torch
        >>> scaled, depth = disp_to_depth(torch.tensor([0.0, 1.0]), 0.1, 100.0)
        >>> depth
        tensor([100.0000,   0.1000])

    Args:
        disp: normalised disparity, any shape (typically ``(B, 1, H, W)``).

    Returns:
        ``(scaled_disp, depth)``, both shaped like ``disp``.
    """
    min_disp = 1 / max_depth
    max_disp = 1 / min_depth
    scaled_disp = min_disp + (max_disp - min_disp) * disp
    depth = 1 / scaled_disp
    return scaled_disp, depth


def depth_to_disp(depth, min_depth: float, max_depth: float):
    """Inverse of :func:`disp_to_depth`: metric depth → normalised disparity (tensor or array)."""
    min_disp = 1 / max_depth
    max_disp = 1 / min_depth
    return (1 / depth - min_disp) / (max_disp - min_disp)
