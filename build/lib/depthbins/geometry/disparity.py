"""Mapping between the network's normalised disparity and metric depth."""

from __future__ import annotations

from torch import Tensor

#: The network's depth range (metres), Monodepth2's: ``disp = 0`` is ``NET_MAX_DEPTH``, ``disp = 1``
#: ``NET_MIN_DEPTH``. Defaults only — a run's range is its ``depth_range`` config, owned by the depth
#: net (:meth:`depthbins.networks.DepthNet.to_depth`). Not the evaluation's 1e-3–80 m cap
#: (:data:`depthbins.metrics.depth_errors.EVAL_MIN_DEPTH`).
NET_MIN_DEPTH = 0.1
NET_MAX_DEPTH = 100.0


def disp_to_depth(disp: Tensor, min_depth: float = NET_MIN_DEPTH, max_depth: float = NET_MAX_DEPTH) -> tuple[Tensor, Tensor]:
    """Normalised disparity in [0, 1] → (scaled disparity, depth), as Monodepth2.

    ``scaled = 1/max_depth + (1/min_depth − 1/max_depth) · disp`` and ``depth = 1/scaled``, so
    ``disp = 0`` gives ``max_depth`` and ``disp = 1`` gives ``min_depth``.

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


def depth_to_disp(depth, min_depth: float = NET_MIN_DEPTH, max_depth: float = NET_MAX_DEPTH):
    """Inverse of :func:`disp_to_depth`: metric depth → normalised disparity (tensor or array)."""
    min_disp = 1 / max_depth
    max_disp = 1 / min_depth
    return (1 / depth - min_disp) / (max_disp - min_disp)
