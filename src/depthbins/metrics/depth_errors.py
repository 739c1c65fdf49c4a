"""Eigen et al.'s depth metrics as Monodepth2's ``evaluate_depth.py`` computes them, per image.

For one image: the predicted *scaled disparity* is resized bilinearly to the ground truth's own size
(with OpenCV, on the CPU, in float32 — Monodepth2's own call; ``F.interpolate`` in float32 puts its
source coordinates ~3e-5 px off at 1242 px, which moved SqRel by 1e-5 relative) and inverted; pixels with ``1e-3 < gt < 80`` inside the Garg crop (rows 0.40810811–0.99189189 of H,
columns 0.03594771–0.96405229 of W, cast to int) are kept; the prediction is multiplied by a fixed
factor (1, or 5.4 for stereo models) and, unless disabled, by the per-image median ratio
``median(gt) / median(pred)``; then clamped to [1e-3, 80]; and the seven errors are computed over the
kept pixels. Dataset figures are means over images.
"""

from __future__ import annotations

import numpy as np
import torch
from torch import Tensor

METRIC_NAMES = ("abs_rel", "sq_rel", "rmse", "rmse_log", "a1", "a2", "a3")
#: How every table names them (the terminal, Markdown and CSV headers), and in LaTeX.
METRIC_LABELS = {"abs_rel": "Abs Rel", "sq_rel": "Sq Rel", "rmse": "RMSE", "rmse_log": "RMSE log", "a1": "δ<1.25", "a2": "δ<1.25²", "a3": "δ<1.25³"}
METRIC_LATEX = {"abs_rel": "Abs Rel", "sq_rel": "Sq Rel", "rmse": "RMSE", "rmse_log": "RMSE log", "a1": r"$\delta<1.25$", "a2": r"$\delta<1.25^2$",
                "a3": r"$\delta<1.25^3$"}
#: The same for a sparsification score of a metric (δ<1.25 is ranked as its outlier share).
SPARSIFICATION_LABELS = {"abs_rel": METRIC_LABELS["abs_rel"], "rmse": METRIC_LABELS["rmse"], "a1": "1−" + METRIC_LABELS["a1"]}
#: The evaluation's cap on depths (metres), Monodepth2's evaluate_depth.py; not the network's range.
EVAL_MIN_DEPTH, EVAL_MAX_DEPTH = 1e-3, 80.0
GARG_CROP = (0.40810811, 0.99189189, 0.03594771, 0.96405229)


def eigen_crop_mask(height: int, width: int, device=None) -> Tensor:
    """Boolean ``(H, W)`` Garg crop, with Monodepth2's ``int32`` truncation of the fractions."""
    crop = _crop_bounds(height, width)
    mask = torch.zeros(height, width, dtype=torch.bool, device=device)
    mask[crop[0] : crop[1], crop[2] : crop[3]] = True
    return mask


def numpy_median(x: Tensor) -> Tensor:
    """``np.median``: the mean of the two middle values for an even count (``torch.median`` returns
    the lower one, which moves the median ratio off Monodepth2's)."""
    if x.numel() <= 16_000_000:  # torch.quantile's input limit
        return torch.quantile(x, 0.5)
    return torch.as_tensor(np.median(x.cpu().numpy()), dtype=x.dtype, device=x.device)


def compute_errors(gt: Tensor, pred: Tensor) -> Tensor:
    """The seven metrics ``(7,)`` (float64) of matched 1-D depths, Monodepth2's ``compute_errors``."""
    gt, pred = gt.double(), pred.double()
    thresh = torch.maximum(gt / pred, pred / gt)
    a1 = (thresh < 1.25).double().mean()
    a2 = (thresh < 1.25**2).double().mean()
    a3 = (thresh < 1.25**3).double().mean()
    rmse = torch.sqrt(((gt - pred) ** 2).mean())
    rmse_log = torch.sqrt(((torch.log(gt) - torch.log(pred)) ** 2).mean())
    abs_rel = (torch.abs(gt - pred) / gt).mean()
    sq_rel = (((gt - pred) ** 2) / gt).mean()
    return torch.stack([abs_rel, sq_rel, rmse, rmse_log, a1, a2, a3])


def _crop_bounds(height: int, width: int) -> np.ndarray:
    """Garg crop ``[top, bottom, left, right]`` with Monodepth2's ``int32`` truncation."""
    return np.array([GARG_CROP[0] * height, GARG_CROP[1] * height, GARG_CROP[2] * width, GARG_CROP[3] * width]).astype(np.int32)


def valid_mask(gt_depth: Tensor, crop: str = "garg", min_depth: float = EVAL_MIN_DEPTH, max_depth: float = EVAL_MAX_DEPTH) -> Tensor:
    """Pixels that count: ``min_depth < gt < max_depth`` inside the Garg crop, or ``gt > 0`` (``crop="none"``)."""
    if crop == "garg":
        H, W = gt_depth.shape[-2:]
        return (gt_depth > min_depth) & (gt_depth < max_depth) & eigen_crop_mask(H, W, gt_depth.device)
    if crop == "none":
        return gt_depth > 0
    raise ValueError(f"crop must be 'garg' or 'none', got {crop!r}")


def valid_indices(gt_depth: Tensor, crop: str = "garg", min_depth: float = EVAL_MIN_DEPTH, max_depth: float = EVAL_MAX_DEPTH) -> Tensor:
    """Row-major flat indices ``(K,)`` of :func:`valid_mask`'s pixels in an ``(H, W)`` map: the same
    pixels in the same order as boolean indexing, found inside the crop rectangle only (the protocol
    indexes three maps per image, and one ``nonzero`` is most of its cost)."""
    if crop == "garg":
        H, W = gt_depth.shape[-2:]
        top, bottom, left, right = (int(v) for v in _crop_bounds(H, W))
        window = gt_depth[top:bottom, left:right]
        rows, cols = ((window > min_depth) & (window < max_depth)).nonzero(as_tuple=True)
        return (rows + top) * W + (cols + left)
    return valid_mask(gt_depth, crop, min_depth, max_depth).flatten().nonzero().squeeze(1)


def scaled_depths(
    pred_disp: Tensor,
    gt_depth: Tensor,
    median_scaling: bool = True,
    scale_factor: float = 1.0,
    crop: str = "garg",
    min_depth: float = EVAL_MIN_DEPTH,
    max_depth: float = EVAL_MAX_DEPTH,
    index: Tensor | None = None,
) -> tuple[Tensor, Tensor, Tensor] | None:
    """The protocol up to the errors: ``(gt (K,), scaled and clamped prediction (K,), median ratio)``
    over the valid pixels (float64), or ``None`` when no pixel is valid. Arguments as :func:`evaluate_image`.
    The median ratio ``median(gt) / median(pred · scale_factor)`` is returned with or without median
    scaling: unapplied, it says how far a metric model's scale is off (1 = metres)."""
    H, W = gt_depth.shape[-2:]
    index = valid_indices(gt_depth, crop, min_depth, max_depth) if index is None else index
    if index.numel() == 0:
        return None
    disp = resize_disparity(pred_disp, (H, W)).flatten().to(gt_depth.device)
    pred, gt = (1 / disp[index]).double() * scale_factor, gt_depth.flatten()[index].double()
    ratio = numpy_median(gt) / numpy_median(pred)
    if median_scaling:
        pred = pred * ratio
    return gt, pred.clamp(min_depth, max_depth), ratio


def evaluate_image(
    pred_disp: Tensor,
    gt_depth: Tensor,
    median_scaling: bool = True,
    scale_factor: float = 1.0,
    crop: str = "garg",
    min_depth: float = EVAL_MIN_DEPTH,
    max_depth: float = EVAL_MAX_DEPTH,
    index: Tensor | None = None,
) -> tuple[Tensor, Tensor] | None:
    """Errors of one image.

    Args:
        pred_disp: ``(h, w)`` scaled disparity (``disp_to_depth``'s first output).
        gt_depth: ``(H, W)`` ground-truth depth (0 = none).
        median_scaling, scale_factor: see the module docstring.
        crop: ``"garg"`` (Eigen split) or ``"none"`` (``gt > 0`` only).
        index: :func:`valid_indices` of ``gt_depth`` if already computed.

    Returns:
        ``(errors (7,), median ratio)`` or ``None`` when no pixel is valid.
    """
    out = scaled_depths(pred_disp, gt_depth, median_scaling, scale_factor, crop, min_depth, max_depth, index)
    if out is None:
        return None
    gt, pred, ratio = out
    return compute_errors(gt, pred), ratio


def resize_disparity(disp: Tensor, size: tuple[int, int]) -> Tensor:
    """``(h, w)`` → ``(H, W)`` bilinear, as Monodepth2's ``cv2.resize(pred_disp, (W, H))`` (float32,
    on the CPU, half-pixel centres); the same values as OpenCV's call, to the bit."""
    import cv2

    array = disp.detach().to("cpu", torch.float32).numpy()
    if array.shape == tuple(size):
        return torch.from_numpy(array.copy())
    return torch.from_numpy(cv2.resize(array, (int(size[1]), int(size[0])), interpolation=cv2.INTER_LINEAR))


def constant_depth_errors(gt_depth: Tensor, crop: str = "garg", index: Tensor | None = None) -> Tensor | None:
    """Errors of a constant-depth predictor under the same median scaling (a floor to beat): after
    median scaling a constant prediction is ``median(gt)`` everywhere, so no prediction is needed."""
    index = valid_indices(gt_depth, crop) if index is None else index
    if index.numel() == 0:
        return None
    gt = gt_depth.flatten()[index].double()
    return compute_errors(gt, numpy_median(gt).expand_as(gt).clamp(EVAL_MIN_DEPTH, EVAL_MAX_DEPTH))


def batch_post_process_disparity(l_disp: Tensor, r_disp: Tensor) -> Tensor:
    """Monodepth2's flip post-processing: ``l_disp`` of the image and ``r_disp`` of its mirror
    already flipped back, ``(B, H, W)``; blends them with ramps near the left and right borders."""
    _, h, w = l_disp.shape
    m_disp = 0.5 * (l_disp + r_disp)
    l = torch.linspace(0, 1, w, dtype=l_disp.dtype, device=l_disp.device).expand(h, w)
    l_mask = (1.0 - torch.clamp(20 * (l - 0.05), 0, 1))[None]
    r_mask = torch.flip(l_mask, dims=[2])
    return r_mask * l_disp + l_mask * r_disp + (1.0 - l_mask - r_mask) * m_disp
