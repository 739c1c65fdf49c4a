"""The interface every discretisation head implements, and the soft-argmax (paper Eq. 6).

Bins live in **normalised disparity** ``[0, 1]``, the space of Monodepth2's sigmoid output: the
soft-argmax ``disp = Σₙ bₙ Pₙ`` therefore goes through the same
:func:`~depthbins.geometry.disparity.disp_to_depth` as the continuous head, and every strategy is evaluated
through one code path.

A head is plain differentiable operations — logits, softmax (Eqs. 4, 11), soft-argmax (Eq. 6) —
in training and in evaluation alike; autograd differentiates them. With ``accel.compile`` the
softmax and soft-argmax, one pure function (:func:`volume`), run through ``torch.compile``
(:mod:`depthbins.compiling`): inductor fuses their forward, and their backward with the gradient the
uniformizing loss sends to the volume, into a few loops over it instead of a tensor per operation.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn as nn
from torch import Tensor

from depthbins.compiling import compiled
from depthbins.geometry.disparity import DepthRange
from depthbins.layers import Conv1x1, Conv3x3
from depthbins.precision import float32_region


@dataclass
class HeadOutput:
    """What a head returns at one decoder scale.

    ``disp (B, 1, H, W)``: normalised disparity in ``[0, 1]``; for discrete heads (else ``None``) ``prob
    (B, N, H, W)``, the volume over the bins, and ``bins``, their values in normalised disparity:
    ``(B, N)`` per image (ADDV, UD, SID) or ``(B, N, H, W)`` per pixel (:mod:`~depthbins.discretization.per_pixel`).
    ``sigma (B, 1, H, W)``: a learned per-pixel scale (> 0) where the decoder predicts one
    (``model.depth_net.sigma``, :mod:`depthbins.losses.likelihood`), else ``None``; any head carries it.
    """

    disp: Tensor
    prob: Tensor | None = None
    bins: Tensor | None = None
    sigma: Tensor | None = None


def soft_argmax(prob: Tensor, bins: Tensor) -> Tensor:
    """Soft-argmax ``d(u,v) = Σₙ bₙ · Pⁿ(u,v)`` (paper Eq. 6): probabilities ``prob (B, N, H, W)`` and
    bins ``(B, N)`` per image, ``(N,)`` shared by the batch or ``(B, N, H, W)`` per pixel → ``(B, 1, H, W)``.

    Example:
        >>> import torch
        >>> prob = torch.tensor([0.5, 0.5]).view(1, 2, 1, 1)   # one pixel, two bins
        >>> soft_argmax(prob, torch.tensor([0.2, 1.0])).flatten()
        tensor([0.6000])
    """
    bins = bins.expand(prob.shape[0], -1) if bins.dim() == 1 else bins
    if prob.dim() != 4 or bins.shape not in (prob.shape, prob.shape[:2]):
        raise ValueError(f"soft_argmax takes prob (B, N, H, W) and bins (B, N), (N,) or (B, N, H, W) of the same B and N, "
                         f"got {tuple(prob.shape)} and {tuple(bins.shape)}")
    if bins.dim() == 4:
        return (prob * bins).sum(1, keepdim=True)
    return torch.einsum("bnhw,bn->bhw", prob, bins).unsqueeze(1)  # Σₙ without materialising the (B, N, H, W) product


def softmax_over_bins(logits: Tensor) -> Tensor:
    """``softmax`` over dim 1 of ``(B, N, H, W)`` logits (Eq. 4; Eq. 11 with τ folded into them)."""
    if logits.is_contiguous(memory_format=torch.channels_last) and not logits.is_contiguous():
        # channels-last: the bins are the innermost dimension, where a softmax is several times
        # faster than over a strided dim 1; the same values, as a (B, N, H, W) view
        return torch.softmax(logits.permute(0, 2, 3, 1), dim=-1).permute(0, 3, 1, 2)
    return torch.softmax(logits, dim=1)


def volume(logits: Tensor, bins: Tensor) -> tuple[Tensor, Tensor]:
    """The volume and its soft-argmax from tempered logits ``(B, N, H, W)`` and bins (as
    :func:`soft_argmax` takes them): ``(prob (B, N, H, W), disp (B, 1, H, W))``, Eqs. 4/11 and 6.
    A pure function, which ``accel.compile`` compiles (:attr:`VolumeHead.compile_volume`)."""
    prob = softmax_over_bins(logits)
    return prob, soft_argmax(prob, bins)


class DiscretizationHead(nn.Module):
    """Base class: ``forward(features (B, C, H, W)) -> HeadOutput``.

    A head treats the images of a batch independently (its output for one image does not depend on
    the others'): the per-image staging of the training step (``accel.staging``,
    :mod:`depthbins.staging`) runs it a few images at a time. A head that pools the batch sets
    :attr:`per_image` to ``False``.
    """

    #: Number of bins, ``None`` for the continuous head.
    num_bins: int | None = None
    #: The head's output for an image depends on that image only (see the class docstring).
    per_image: bool = True

    def runs_per_image(self) -> bool:
        """:attr:`per_image`, and no BatchNorm in training mode inside (its statistics pool the batch)."""
        return self.per_image and not any(isinstance(m, nn.modules.batchnorm._BatchNorm) and m.training for m in self.modules())

    @property
    def is_discrete(self) -> bool:
        return self.num_bins is not None

    def forward(self, features: Tensor) -> HeadOutput:  # pragma: no cover - interface
        raise NotImplementedError


#: Initialisations of the logits convolution — PyTorch's default (Kaiming-uniform, a nearly uniform
#: volume) or zeros (an exactly uniform one, whose ``|·|`` uniformizing gradient is 0 at the start).
LOGITS_INITS = ("default", "zero")
#: Kernels of the logits convolution — 3 (a reflection-padded 3×3, as Monodepth2's ``dispconv``) or 1
#: (each pixel's logits from its own features); the paper says only "convolutional kernels".
LOGITS_KERNELS = (3, 1)


class ProbabilityEstimator(nn.Module):
    """Probability estimator (paper Sec. 3.2, Eqs. 4 and 11): conv → N logits → softmax(Y / τ).

    The convolution is a reflection-padded 3×3 like Monodepth2's ``dispconv`` (``kernel=3``, the
    default) or a 1×1 (``kernel=1``, the other reading of the paper's "convolutional kernels").
    The temperature is folded into the convolution (``softmax(conv_{w/τ, b/τ}(X))``): the same
    function and gradients as dividing the logits, without a second ``(B, N, H, W)`` tensor; for τ a
    power of two (the default 0.5) the values are bit-identical too.
    """

    def __init__(self, in_channels: int, num_bins: int, temperature: float = 1.0, init: str = "default", kernel: int = 3):
        super().__init__()
        if init not in LOGITS_INITS:
            raise ValueError(f"logits_init must be one of {LOGITS_INITS}, got {init!r}")
        if kernel not in LOGITS_KERNELS or isinstance(kernel, bool):
            raise ValueError(f"logits_kernel must be one of {LOGITS_KERNELS}, got {kernel!r}")
        self.logits = Conv3x3(in_channels, num_bins) if kernel == 3 else Conv1x1(in_channels, num_bins)
        self.temperature = float(temperature)
        if init == "zero":  # an exactly uniform volume at the start (see docs/uniformizing.md)
            nn.init.zeros_(self.logits.conv.weight)
            nn.init.zeros_(self.logits.conv.bias)

    def tempered_logits(self, features: Tensor) -> Tensor:
        """``Y / τ`` ``(B, N, H, W)``: the logits with the temperature folded into the convolution."""
        if self.temperature == 1.0:
            return self.logits(features)
        conv, inv_tau = self.logits.conv, 1.0 / self.temperature
        return conv._conv_forward(self.logits.pad(features), conv.weight * inv_tau, conv.bias * inv_tau)  # the module's own route

    def forward(self, features: Tensor) -> Tensor:
        """``(B, C, H, W)`` → probabilities ``(B, N, H, W)``."""
        return softmax_over_bins(self.tempered_logits(features))


class VolumeHead(DiscretizationHead):
    """The discrete heads' common part (UD, SID, ADDV): a :class:`ProbabilityEstimator` with the
    sharpening temperature, bins from :meth:`bins_for`, and the soft-argmax.

    Args:
        in_channels: decoder channels C at this scale.
        num_bins: N ≥ 2.
        temperature: τ ∈ (0, 1] (1 = plain softmax).
        logits_init: ``default`` | ``zero`` initialisation of the logits convolution.
        logits_kernel: 3 | 1, the logits convolution's kernel (:data:`LOGITS_KERNELS`).
    """

    #: :func:`volume` through ``torch.compile`` in training (``accel.compile``; set by
    #: :class:`~depthbins.model.DepthPoseModel`); eager in evaluation and without a gradient.
    compile_volume: bool = False

    def __init__(self, in_channels: int, num_bins: int = 32, temperature: float = 1.0, logits_init: str = "default", logits_kernel: int = 3):
        super().__init__()
        if not isinstance(num_bins, int) or isinstance(num_bins, bool) or num_bins < 2:
            raise ValueError(f"bins must be an integer >= 2, got {num_bins!r}")
        if not (0.0 < float(temperature) <= 1.0):
            raise ValueError(f"temperature (tau) must lie in (0, 1], got {temperature!r}")
        self.num_bins = int(num_bins)
        self.prob = ProbabilityEstimator(in_channels, num_bins, temperature, logits_init, logits_kernel)

    @property
    def temperature(self) -> float:
        """τ, stored once, in the probability estimator (1.0 in an inference copy, which folds τ into
        the convolution's weights)."""
        return self.prob.temperature

    def bins_for(self, features: Tensor) -> Tensor:  # pragma: no cover - interface
        """``(B, N)`` representative values (normalised disparity) for these features."""
        raise NotImplementedError

    @float32_region
    def forward(self, features: Tensor) -> HeadOutput:
        bins = self.bins_for(features)
        logits = self.prob.tempered_logits(features)
        if self.compile_volume and self.training and torch.is_grad_enabled():
            prob, disp = compiled(volume)(logits, bins)
        else:
            prob, disp = volume(logits, bins)
        return HeadOutput(disp=disp, prob=prob, bins=bins)


class FixedBinsHead(VolumeHead):
    """A discrete head with *fixed* bins (UD, SID). Subclasses supply them through
    :meth:`make_bins`; they are a buffer ``(N,)`` (saved with the model, moved with it between
    devices) returned expanded to ``(B, N)``."""

    def __init__(self, in_channels: int, num_bins: int = 32, temperature: float = 1.0, logits_init: str = "default",
                 depth_range: DepthRange | None = None, min_depth: float | None = None, max_depth: float | None = None, range_required: bool = True,
                 logits_kernel: int = 3):
        super().__init__(in_channels, num_bins, temperature, logits_init, logits_kernel)
        if depth_range is None and range_required:
            raise ValueError(f"{type(self).__name__} places its bins in metres and needs the network's depth range: build it through "
                             "DepthNet (which passes its own) or pass depth_range=DepthRange(min_depth, max_depth)")
        if depth_range is not None:
            depth_range = depth_range if isinstance(depth_range, DepthRange) else DepthRange(*depth_range)
            depth_range.check_agrees(min_depth, max_depth, f"the {type(self).__name__} config")
        self.depth_range = depth_range
        self.register_buffer("bin_values", self.make_bins().to(torch.float32), persistent=True)

    def make_bins(self) -> Tensor:  # pragma: no cover - interface
        raise NotImplementedError

    def bins_for(self, features: Tensor) -> Tensor:
        return self.bin_values.to(features.dtype).expand(features.shape[0], -1)


def bin_positions(num_bins: int, endpoints: str) -> Tensor:
    """Positions ``tₙ ∈ [0, 1]`` of N representative values, float64 ``(N,)``.

    ``"inclusive"`` (default for UD/SID): ``tₙ = (n − 1)/(N − 1)`` — the first and last bins sit at the
    ends of the range, which is then exactly the continuous head's range. ``"upper"``: ``tₙ = n/N`` —
    the values ADDV produces when all its widths are equal (cumulative sum of equal widths divided by
    the max), i.e. UD as the special case of ADDV the paper describes. ``"center"``: ``(n − ½)/N``.
    """
    n = torch.arange(1, num_bins + 1, dtype=torch.float64)
    if endpoints == "inclusive":
        return (n - 1) / (num_bins - 1)
    if endpoints == "upper":
        return n / num_bins
    if endpoints == "center":
        return (n - 0.5) / num_bins
    raise ValueError(f"endpoints must be 'inclusive', 'upper' or 'center', got {endpoints!r}")
