"""The discrete volume, fused: logits conv → softmax (Eqs. 4, 11) → soft-argmax (Eq. 6) → weighted bin
occupancy (the ``P_avg`` of Eq. 8), with a hand-written backward pass, a few images at a time.

Written as separate autograd operations, a training step at 416×128, B = 8, N = 128 holds several
``B × N × H × W`` tensors of 218 MB at once (the logits, the volume, the two rank-one gradients of
the soft-argmax and the occupancy — each materialised by a ``bmm`` with an inner dimension of 1 —
their sum and the softmax gradient), and every one of them is a fresh allocation whose pages fault
in on first touch. That made ADDV-128 cost 1.4× the continuous head's step and 1.2× its memory.

Here no full volume ever exists in training. :func:`volume_head` takes the head's padded features
``X`` and its (temperature-scaled) 3×3 logits convolution and, image by image (a few at a time for
small maps, see :data:`CHUNK_BYTES`), computes the logits ``y``, ``P = softmax(y)`` and
``d = Σₙ bₙ Pₙ``. The occupancy ``Tₙ = Σₓ w(x) Pₙ(x)`` needs the auto-mask weights ``w``, known
only after ``d`` was used for warping. A volume of at most :data:`CACHE_BYTES` keeps its chunks of
``P`` from the forward until its backward has read them (it is computed once); a larger one holds
them only until the occupancy has read them (:data:`HOLD_FOR_OCCUPANCY`: the objective reads it
right after that scale's photometric loss, so they are gone before the step's peak), and the
backward recomputes it chunk by chunk. With the hold off, a larger volume keeps only ``Σₓ Pₙ(x)``
per image and the occupancy recomputes ``P`` at the fewer of the pixels that the auto-mask keeps or
drops (:meth:`Volume.sparse_weighted_sum`). The backward applies, per chunk,

    ∂L/∂yₙ = Pₙ · ( g_d (bₙ − d) + w (g_Tₙ − Σₘ Pₘ g_Tₘ) ),    ∂L/∂bₙ = Σₓ g_d Pₙ,

then the convolution's own backward (input, weight, bias) on that chunk —
:func:`conv3x3_backward`, whose weight gradient on the CPU avoids oneDNN's slow channels-last one. The bracket is, per pixel
and bin, ``a(x) + g_d(x) bₙ + w(x) g_Tₙ`` with ``a = −g_d d − w Σₘ Pₘ g_Tₘ``: a product of a
``(pixels, 3)`` and a ``(3, N)`` matrix (one more column and row per uniformizing term read), one batched
product over blocks of pixels that writes it in the volume's layout (five broadcast passes over the
chunk before). With ``loss.compile`` the bracket, the multiply by ``P``, ``∂L/∂b`` and, for a chunk
that was not kept, its softmax are one compiled graph instead (:func:`fused_logits_grad`). The occupancy's backward
does not compute a gradient itself: it leaves ``(g_T, w)`` in the :class:`Volume`, and the main
backward — which autograd runs after it, because it needs the gradient of the ``token`` output the
occupancy consumed — folds them into the same pass.

With the staged backward (``loss.staged_backward``, :mod:`depthbins.losses.staged`, the training
default) a volume's backward runs within its own scale's loss, before the later scales' forward
tensors exist, so :class:`~depthbins.discretization.base.ProbabilityEstimator` keeps every volume
(``keep=True``, ``loss.keep_volumes``) and nothing is recomputed; ``loss.keep_volumes=false`` keeps
the rule above without the hold (``keep=False``). Staged per image (``loss.stage_images``; the
default at the paper's sizes) the objective calls the head on one image's features at a time, so a kept volume is one
image's.

The price of a large volume is one more forward pass of the logits convolution per step (and, with
the hold off, part of another: the occupancy's pixels); the gain
is the memory (no such volume and no gradient of it at the backward's peak) and the page faults. Values and
gradients equal the unfused operations to float32 round-off (``tests/test_volume.py``, float64
``gradcheck``). Channels-last features keep their layout throughout. Evaluation does not come here:
without autograd the heads take the plain path, which also returns the whole ``prob``.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import Tensor

from depthbins.compiling import compiled as compiled_form

#: Largest chunk of the volume computed at once (bytes): one image at scale 0 of 416×128 with
#: N = 64 fits, so chunks stay below glibc's mmap threshold and are reused rather than faulted in.
CHUNK_BYTES = 16 * 2**20

#: Largest volume (bytes, all images of one head call) whose forward chunks are kept until its
#: backward (read by the occupancy and the backward: the volume is computed once); a larger one is
#: recomputed at some of its pixels for the occupancy and wholly in the backward. Keeping saves
#: those passes of the logits convolution and the softmax, but what is kept sits on top of the step's
#: peak (the start of the backward): at 416×128, B = 8 the scale-0 volume of ADDV-128 alone is
#: 218 MB, +6 % of the continuous step's peak RSS. The default keeps every volume of ADDV-32 and
#: scales 1–3 of ADDV-128 (72 MB either way), recomputes ADDV-128's scale 0
#: (``bench/train_step.py``; its ``addv-*-cached`` rows keep everything).
CACHE_BYTES = 64 * 2**20

#: A volume larger than :data:`CACHE_BYTES` keeps its forward chunks until the occupancy has read
#: them (then drops them; the backward recomputes it): the objective reads a scale's occupancy right
#: after that scale's photometric loss, scale 0 first, so what is held is gone before the later
#: scales' loss tensors exist, and the occupancy costs no recomputation at all. ADDV-128 at 416×128,
#: B = 8: 25 against 136–175 ms a step under a 51 % auto-mask, for +57 MiB (+1.6 %) of peak RSS
#: (medians of 8 alternated processes, ``bench/README.md``). Off: the occupancy recomputes ``P`` at
#: some pixels (:meth:`Volume.sparse_weighted_sum`), as before.
HOLD_FOR_OCCUPANCY = True


def is_channels_last(t: Tensor) -> bool:
    """``(B, N, H, W)`` stored with N innermost (and not also plainly contiguous)."""
    return t.dim() == 4 and t.is_contiguous(memory_format=torch.channels_last) and not t.is_contiguous()


def _matrix(prob: Tensor) -> tuple[Tensor, bool]:
    """The volume as a per-image matrix without a copy: ``(B, HW, N)`` for channels-last storage,
    ``(B, N, HW)`` otherwise; and which one it is."""
    B, N, H, W = prob.shape
    if is_channels_last(prob):
        return prob.permute(0, 2, 3, 1).reshape(B, H * W, N), True
    return prob.reshape(B, N, H * W), False


def contract_bins(prob: Tensor, per_bin: Tensor) -> Tensor:
    """``Σₙ vₙ Pₙ(x)`` ``(B, 1, H, W)`` for ``v (B, N)``: one matmul per image on the volume as it is
    stored (``einsum`` may pick a transposed layout and copy the whole volume)."""
    B, N, H, W = prob.shape
    matrix, cl = _matrix(prob)
    out = torch.bmm(matrix, per_bin.unsqueeze(2)) if cl else torch.bmm(per_bin.unsqueeze(1), matrix)
    return out.view(B, 1, H, W)


#: Pixel blocks a contraction over the pixels is split into, images × blocks at least this many: a
#: ``(1, HW) × (HW, N)`` product runs on one thread on the CPU (MKL's matrix-vector path), the same
#: product as a batch of blocks summed afterwards on all of them (2.5 against 5.1 ms for one image at
#: scale 0 of 416×128, N = 128, 2 threads).
PIXEL_BLOCKS = 16


def pixel_blocks(images: int, pixels: int) -> int:
    """How many blocks to split ``pixels`` rows of each of ``images`` matrices into (a power of two
    dividing ``pixels``, up to ``images × blocks ≥`` :data:`PIXEL_BLOCKS`)."""
    k = 1
    while images * k < PIXEL_BLOCKS and pixels % (2 * k) == 0:
        k *= 2
    return k


def contract_pixels(prob: Tensor, per_pixel: Tensor) -> Tensor:
    """``Σₓ u(x) Pₙ(x)`` ``(B, N)`` for ``u (B, 1, H, W)``: a row vector times the channels-last
    matrix (``uᵀ M``; the same product as ``Mᵀ u`` in 1/5 of its time on the CPU, where the
    transposed operand took a slow matrix-vector path), the pixels in :func:`pixel_blocks` blocks
    (one batched product, then a sum over the blocks)."""
    B, N, H, W = prob.shape
    matrix, cl = _matrix(prob)
    if cl:
        k = pixel_blocks(B, H * W)
        rows = per_pixel.reshape(B * k, 1, H * W // k)
        return torch.bmm(rows, matrix.reshape(B * k, H * W // k, N)).view(B, k, N).sum(1)
    return torch.bmm(matrix, per_pixel.reshape(B, H * W, 1)).view(B, N)


def softmax_bins(logits: Tensor) -> Tensor:
    """Softmax over the bins, over the innermost dimension for channels-last logits (3× faster
    there than a strided dim-1 softmax; the same values)."""
    if is_channels_last(logits):
        return torch.softmax(logits.permute(0, 2, 3, 1), dim=-1).permute(0, 3, 1, 2)
    return torch.softmax(logits, dim=1)


def fused_forward_chunk(logits: Tensor, bins: Tensor) -> tuple[Tensor, Tensor]:
    """``(P, d)`` of channels-last logits ``(b, N, h, w)`` and bins ``(b, N)``: the softmax over the
    bins and the soft-argmax ``d = Σₙ bₙ Pₙ`` ``(b, 1, h, w)`` written as one per-pixel expression over
    the innermost (bin) dimension, for ``torch.compile`` to fuse into one pass (eager: a softmax, then a
    matrix-vector product reading the volume again)."""
    y = logits.permute(0, 2, 3, 1)  # (b, h, w, N), the storage order
    p = torch.softmax(y, dim=-1)
    d = (p * bins[:, None, None, :]).sum(-1)
    return p.permute(0, 3, 1, 2), d.unsqueeze(1)


def fused_logits_grad(prob: Tensor, bins: Tensor, disp: Tensor, g_disp: Tensor, *pending: Tensor) -> tuple[Tensor, Tensor]:
    """``(∂L/∂y, ∂L/∂b)`` for a channels-last ``prob`` ``(b, N, h, w)``: ``∂L/∂y = P · (g_d (b − d) +
    Σ w (g_T − Σₘ Pₘ g_Tₘ))`` (the module docstring's bracket times ``P``) and ``∂L/∂bₙ = Σₓ g_d Pₙ``
    ``(b, N)``, as per-pixel expressions for ``torch.compile`` to fuse (eager: two contractions, the
    bracket's product and the multiply, four passes over the chunk). ``pending`` alternates
    ``g_T (b, N)`` and ``w (b, 1, h, w)``, one pair per occupancy read."""
    p = prob.permute(0, 2, 3, 1)  # (b, h, w, N)
    g = g_disp.permute(0, 2, 3, 1)
    bracket = g * (bins[:, None, None, :] - disp.permute(0, 2, 3, 1))
    for g_total, weights in zip(pending[0::2], pending[1::2]):
        gt = g_total[:, None, None, :]
        bracket = bracket + weights.permute(0, 2, 3, 1) * (gt - (p * gt).sum(-1, keepdim=True))
    return (p * bracket).permute(0, 3, 1, 2), (p * g).sum((1, 2))


def fused_recomputed_grad(logits: Tensor, bins: Tensor, disp: Tensor, g_disp: Tensor, *pending: Tensor) -> tuple[Tensor, Tensor]:
    """:func:`fused_logits_grad` of a chunk that was not kept, from its recomputed channels-last
    logits: the softmax in the same compiled graph (eager: one more pass writing ``P``)."""
    return fused_logits_grad(softmax_bins(logits), bins, disp, g_disp, *pending)


class Volume:
    """The probability volume of one head call in training, never stored whole: it recomputes its
    values chunk by chunk from the saved features. :meth:`weighted_sum` is differentiable (through
    the main backward, see the module docstring); :meth:`prob` and :meth:`argmax_totals` are for
    monitors (no gradient)."""

    def __init__(self, x_padded: Tensor, weight: Tensor, bias: Tensor, num_bins: int, shape: tuple[int, int, int, int], compiled: bool = False):
        self.x, self.weight, self.bias = x_padded.detach(), weight.detach(), bias.detach()
        self.num_bins = num_bins
        # the per-chunk arithmetic after the convolution through torch.compile (channels-last features only)
        self.compiled = bool(compiled) and is_channels_last(self.x)
        self.shape = shape  # (B, N, H, W)
        self.token: Tensor | None = None
        self.cache: list[Tensor | None] | None = None  # the forward's chunks of P, kept until the backward has read them
        self.held = False  # the cache is only held until the occupancy has read it (HOLD_FOR_OCCUPANCY)
        self.totals: Tensor | None = None  # Σₓ Pₙ(x) (B, N) from the forward of a volume that is not kept
        self.pending: list[tuple[Tensor, Tensor]] = []  # (g_T (B, N), w (B, 1, H, W)) left by the occupancy's backward

    # -------------------------------------------------------------------- chunks
    def chunks(self):
        B, N, H, W = self.shape
        step = max(1, CHUNK_BYTES // max(1, N * H * W * self.x.element_size()))
        for start in range(0, B, step):
            yield slice(start, min(B, start + step))

    def chunk_logits(self, sl: slice) -> Tensor:
        return F.conv2d(self.x[sl], self.weight, self.bias)

    def chunk_prob(self, sl: slice) -> Tensor:
        return softmax_bins(self.chunk_logits(sl))

    def chunk_forward(self, sl: slice, bins: Tensor) -> tuple[Tensor, Tensor]:
        """``(P, d)`` of one chunk: the softmax volume and its soft-argmax with ``bins (b, N)``."""
        logits = self.chunk_logits(sl)
        if self.compiled:
            return compiled_form(fused_forward_chunk)(logits, bins)
        prob = softmax_bins(logits)
        return prob, contract_bins(prob, bins)

    def cached_probs(self, release: bool = False, logits: bool = False):
        """``(slice, P chunk)`` pairs: the forward's kept chunks (each dropped once yielded with
        ``release``, the backward's use), else recomputed — as the chunk's logits with ``logits``
        for a volume that is not kept."""
        cache = self.cache
        if release:
            self.cache = None
        for i, sl in enumerate(self.chunks()):
            if cache is None:
                yield sl, (self.chunk_logits(sl) if logits else self.chunk_prob(sl))
                continue
            prob = cache[i]
            if release:
                cache[i] = None
            yield sl, prob

    def pixel_probs(self, image: int, pixels: Tensor) -> Tensor:
        """``P`` at some pixels of one image, ``(n, N)`` for a boolean ``pixels (H, W)``: their im2col
        rows (a strided view of the padded features, gathered) times the logits convolution's matrix,
        then the softmax — the same values as :meth:`chunk_prob` there to float32 round-off."""
        N, C = self.num_bins, self.x.shape[1]
        cols = im2col_view(self.x[image:image + 1])[0][pixels].reshape(-1, 9 * C)
        logits = torch.addmm(self.bias, cols, self.weight.permute(0, 2, 3, 1).reshape(N, 9 * C).t())
        return torch.softmax(logits, dim=1)

    def sparse_weighted_sum(self, weights: Tensor) -> Tensor:
        """``Σₓ w(x) Pₙ(x)`` ``(B, N)`` of a volume that was not kept, from ``P`` at the fewer of two
        pixel sets per image: those with ``w > 0`` (the sum itself), or those with ``w < 1`` (the
        forward's ``Σₓ Pₙ(x)`` minus ``Σₓ (1 − w) Pₙ``). An auto-mask keeps most pixels or drops most,
        so either way this reads a fraction of the volume instead of recomputing all of it; at worst
        (every weight fractional) it is one full recomputation, as before."""
        B, N, H, W = self.shape
        out = weights.new_zeros(B, N)
        for i in range(B):
            w = weights[i, 0]
            nonzero, short = w > 0, w < 1
            if int(nonzero.sum()) <= int(short.sum()):
                if nonzero.any():
                    out[i] = w[nonzero] @ self.pixel_probs(i, nonzero)
            else:
                out[i] = self.totals[i] - (1 - w[short]) @ self.pixel_probs(i, short)
        return out

    # -------------------------------------------------------------------- readers
    def weighted_sum(self, weights: Tensor) -> Tensor:
        """``Tₙ = Σₓ w(x) Pₙ(x)`` ``(B, N)`` for non-negative weights ``(B, 1, H, W)`` (no gradient to
        the weights: they are the auto-mask)."""
        B, N, H, W = self.shape
        if weights.shape != (B, 1, H, W):
            raise ValueError(f"weights {tuple(weights.shape)} do not match the volume {self.shape}")
        return _WeightedSum.apply(self.token, weights.detach().to(self.x.dtype), self)

    @torch.no_grad()
    def prob(self) -> Tensor:
        """The whole volume ``(B, N, H, W)`` (allocated here; for monitors and tests)."""
        return torch.cat([prob for _, prob in self.cached_probs()])

    @torch.no_grad()
    def argmax_totals(self, weights: Tensor) -> Tensor:
        """``Σₓ w(x) [argmax P(x) = n]`` ``(B, N)`` (the gradient-free L_u^(i))."""
        B, N, H, W = self.shape
        out = []
        for sl in self.chunks():
            idx = self.chunk_logits(sl).argmax(1).flatten(1)  # argmax(softmax) = argmax(logits)
            out.append(torch.zeros(idx.shape[0], N, dtype=weights.dtype, device=idx.device).scatter_add_(1, idx, weights[sl].flatten(1)))
        return torch.cat(out)


#: Largest im2col matrix (bytes) built at once for the logits convolution's weight gradient (one image at
#: scale 0 of 416×128 with C = 16: 31 MB, below the raised mmap threshold of 32 MiB).
COLS_BYTES = 32 * 2**20

#: Bin counts from which the CPU's channels-last weight gradient is one matrix product (see :func:`conv3x3_backward`;
#: measured inside the head, ``bench/weight_grad_in_head.py``).
PRODUCT_MIN_BINS = 32


def im2col_view(x: Tensor) -> Tensor:
    """The 3×3 windows of padded features ``(b, C, h + 2, w + 2)`` as a view ``(b, h, w, 3, 3, C)``
    of their storage (no copy; ``[..., i, j, c]`` is tap ``(i, j)`` of channel ``c``, the order of
    ``weight.permute(0, 2, 3, 1)``); flattening its last three dimensions is the im2col matrix."""
    b, C, hp, wp = x.shape
    xs = x.permute(0, 2, 3, 1)  # (b, h + 2, w + 2, C), whatever the storage order
    sb, sh, sw, sc = xs.stride()
    return xs.as_strided((b, hp - 2, wp - 2, 3, 3, C), (sb, sh, sw, sh, sw, sc))


def conv3x3_weight_grad(grad: Tensor, x: Tensor, bias: bool = True) -> tuple[Tensor, Tensor | None]:
    """``(∂L/∂W (N, C, 3, 3), ∂L/∂b (N,))`` (``None`` for the bias without ``bias``: the sum is a
    pass over ``grad``) of the valid 3×3 convolution of channels-last ``x
    (b, C, h + 2, w + 2)`` whose output ``(b, N, h, w)`` (channels-last) has the gradient ``grad``:
    ``∂L/∂Wᵀ = cols(X)ᵀ · G``, a ``(9C, b·h·w) × (b·h·w, N)`` matrix product per :data:`COLS_BYTES`
    of the im2col matrix ``cols``, which a strided view of the channels-last storage gives with one
    copy; the product runs as a batch of 4 pixel blocks summed afterwards (0.75–0.85× the single
    product's time at every scale of 416×128, N = 128, 2 threads). The same values as the convolution's backward to float32 round-off (the pixels summed in
    another order)."""
    b, N, h, w = grad.shape
    C = x.shape[1]
    windows = im2col_view(x)
    g = grad.permute(0, 2, 3, 1)  # (b, h, w, N)
    per = max(1, COLS_BYTES // max(1, h * w * 9 * C * x.element_size()))
    g_wt = x.new_zeros(9 * C, N)  # ∂L/∂Wᵀ
    for start in range(0, b, per):
        n = min(b, start + per) - start
        cols = windows[start:start + n].reshape(n * h * w, 9 * C)  # the one copy
        grads = g[start:start + n].reshape(n * h * w, N)
        k = min(4, pixel_blocks(1, n * h * w))
        if k > 1:  # colsᵀ G as a batch of pixel blocks: 0.75-0.85x the single product's time (docstring)
            rows = n * h * w // k
            g_wt += torch.bmm(cols.view(k, rows, 9 * C).transpose(1, 2), grads.view(k, rows, N)).sum(0)
        else:
            g_wt.addmm_(cols.t(), grads)
    return g_wt.view(3, 3, C, N).permute(3, 2, 0, 1), (g.sum((0, 1, 2)) if bias else None)


def conv3x3_backward(grad: Tensor, x: Tensor, weight: Tensor, mask: list[bool], padding: tuple[int, int] = (0, 0),
                     product_from: int = PRODUCT_MIN_BINS) -> tuple[Tensor | None, Tensor | None, Tensor | None]:
    """``(∂L/∂x, ∂L/∂W, ∂L/∂b)`` (those ``mask`` asks for) of the stride-1 3×3 convolution
    ``conv2d(x, W, b, padding=padding)`` (zero padding; the heads pass padded features and no
    padding) whose output has the gradient ``grad`` — aten's ``convolution_backward``, except for the
    weight and bias of channels-last tensors on the CPU, where oneDNN's weight gradient took 1.3–4×
    the time of the other routes (``bench/conv_backward.py``, its record in ``bench/records/``): there
    it is :func:`conv3x3_weight_grad`'s single product for ``N ≥ product_from`` output channels
    (the heads: :data:`PRODUCT_MIN_BINS` = 32 bins, 0.33–0.59× oneDNN's time for N = 128 on its own;
    the networks' convolutions, :mod:`depthbins.networks.cpu_conv`, choose theirs when they are
    swapped), else aten's on NCHW copies. For N = 32 the routes on their own looked the other way
    round, but inside the head (``bench/weight_grad_in_head.py``, the head's forward and backward
    with L_u) the product took ~270 ms against ~370–400 ms at scale 0 and ~150 against ~200 ms at
    scale 1; for N = 16 the copies stay ahead (~185 against ~205 ms at scale 0). The route is a
    speed choice measured on this project's 2-core CPU; the values are the same to float32
    round-off."""
    N = weight.shape[0]
    need_x, need_w, need_b = mask
    pad = list(padding)
    gi = gw = gb = None
    if x.device.type == "cpu" and (need_w or need_b) and is_channels_last(x) and is_channels_last(grad):
        if need_x:
            gi = torch.ops.aten.convolution_backward(grad, x, weight, [N], [1, 1], pad, [1, 1], False, [0, 0], 1, [True, False, False])[0]
        if N >= product_from:
            ph, pw = padding
            padded = F.pad(x, (pw, pw, ph, ph)).contiguous(memory_format=torch.channels_last) if ph or pw else x
            gw, gb = conv3x3_weight_grad(grad, padded, bias=need_b)
        else:
            _, gw, gb = torch.ops.aten.convolution_backward(grad.contiguous(), x.contiguous(), weight, [N], [1, 1], pad, [1, 1], False, [0, 0], 1,
                                                            [False, need_w, need_b])
        return gi, (gw if need_w else None), (gb if need_b else None)
    if any(mask):
        gi, gw, gb = torch.ops.aten.convolution_backward(grad, x, weight, [N], [1, 1], pad, [1, 1], False, [0, 0], 1, mask)
    return gi, gw, gb


def _bracket(prob: Tensor, bins: Tensor, disp: Tensor, g_disp: Tensor | None, pending: list[tuple[Tensor, Tensor]]) -> Tensor:
    """``g_d (bₙ − d) + Σ w (g_Tₙ − Σₘ Pₘ g_Tₘ)`` ``(b, N, h, w)`` in ``prob``'s layout, as the
    product of per-pixel columns ``[a, g_d, w…]`` and per-bin rows ``[1, b, g_T…]`` (module docstring)."""
    nb, N, h, w = prob.shape
    columns, rows = [], []
    a = None
    if g_disp is not None:
        g = g_disp.reshape(nb, h * w)
        a = -(g * disp.reshape(nb, h * w))
        columns.append(g)
        rows.append(bins)
    for g_total, weights in pending:
        wt = weights.reshape(nb, h * w)
        seen = contract_bins(prob, g_total).reshape(nb, h * w).mul_(wt)
        a = -seen if a is None else a.sub_(seen)
        columns.append(wt)
        rows.append(g_total)
    if a is None:
        return torch.zeros_like(prob)
    u = torch.stack([a, *columns], 2)  # (b, hw, k)
    v = torch.stack([torch.ones_like(rows[0]), *rows], 1)  # (b, k, N)
    out = torch.empty_like(prob)
    matrix, cl = _matrix(out)  # (b, hw, N) channels-last, else (b, N, hw): views of out
    if cl:
        # one batched product over pixel blocks (a plain mm per image with an inner dimension of 3
        # took 1.6x as long: MKL's path for it uses one thread)
        blocks = pixel_blocks(nb, h * w)
        torch.bmm(u.reshape(nb * blocks, h * w // blocks, -1), v.repeat_interleave(blocks, 0),
                  out=matrix.reshape(nb * blocks, h * w // blocks, N))
    else:
        for i in range(nb):
            torch.mm(v[i].t(), u[i].t(), out=matrix[i])
    return out


class _VolumeHead(torch.autograd.Function):
    """``(x_padded, weight, bias, bins) → (disp, token)``; see the module docstring."""

    @staticmethod
    def forward(ctx, x: Tensor, weight: Tensor, bias: Tensor, bins: Tensor, box: list, compiled: bool, keep_all: bool | None = None):
        B = x.shape[0]
        N, H, W = weight.shape[0], x.shape[2] - 2, x.shape[3] - 2
        volume = Volume(x, weight, bias, N, (B, N, H, W), compiled)
        disp = x.new_empty(B, 1, H, W)
        keep = bool(keep_all) or B * N * H * W * x.element_size() <= CACHE_BYTES
        volume.held = not keep and HOLD_FOR_OCCUPANCY and keep_all is None
        volume.cache = [] if keep or volume.held else None
        if volume.cache is None:
            volume.totals = x.new_empty(B, N)
        for sl in volume.chunks():
            prob, disp[sl] = volume.chunk_forward(sl, bins[sl])
            if volume.cache is not None:
                volume.cache.append(prob)  # for the occupancy (and the backward, if kept)
            else:
                volume.totals[sl] = prob.sum((2, 3))  # for the occupancy (Volume.sparse_weighted_sum)
        token = x.new_zeros(())
        volume.token = token
        box.append(volume)
        ctx.volume = volume
        ctx.save_for_backward(x, weight, bias, bins, disp)
        return disp, token

    @staticmethod
    def backward(ctx, g_disp: Tensor | None, _g_token):
        x, weight, bias, bins, disp = ctx.saved_tensors
        volume = ctx.volume
        # token -> this node -> ctx -> volume -> token is a reference cycle that only Python's
        # cyclic collector frees (and it runs rarely in a training loop: the features it holds grew
        # the resident set by ~65 MB a step at 416x128, B = 8); cut it here (the occupancy, which
        # needs the token, has been computed by now; a repeated backward still finds the volume).
        volume.token = None
        pending, volume.pending = volume.pending, []
        need_x, need_w, need_b, need_bins = ctx.needs_input_grad[:4]
        g_x = torch.empty_like(x) if need_x else None
        g_w = torch.zeros_like(weight) if need_w else None
        g_b = torch.zeros_like(bias) if need_b else None
        g_bins = torch.zeros_like(bins) if need_bins else None
        fused = volume.compiled and g_disp is not None
        kept = volume.cache is not None  # else cached_probs recomputes (the logits, for the fused form)
        for sl, prob in volume.cached_probs(release=True, logits=fused):  # kept since the forward, or recomputed
            chunk_pending = [(g[sl], w[sl]) for g, w in pending]
            if fused:  # one compiled pass: the softmax of a recomputed chunk, the bracket times P, Σₓ g_d P
                form = compiled_form(fused_logits_grad if kept else fused_recomputed_grad)
                g_logits, chunk_g_bins = form(prob, bins[sl], disp[sl], g_disp[sl], *[t for pair in chunk_pending for t in pair])
                if need_bins:
                    g_bins[sl] = chunk_g_bins
            else:
                if need_bins and g_disp is not None:
                    g_bins[sl] = contract_pixels(prob, g_disp[sl])
                if not (need_x or need_w or need_b):
                    continue
                g_logits = _bracket(prob, bins[sl], disp[sl], g_disp[sl] if g_disp is not None else None, chunk_pending)
                g_logits.mul_(prob)
            del prob
            if not (need_x or need_w or need_b):
                continue
            gi, gw, gb = conv3x3_backward(g_logits, x[sl], weight, [need_x, need_w, need_b])
            if need_x:
                g_x[sl] = gi
            if need_w:
                g_w += gw
            if need_b:
                g_b += gb
        return g_x, g_w, g_b, g_bins, None, None, None


class _WeightedSum(torch.autograd.Function):
    """``(token, w) → Σₓ w Pₙ``, recomputing ``P``; its backward hands ``(g_T, w)`` to the head's."""

    @staticmethod
    def forward(ctx, token: Tensor, weights: Tensor, volume: Volume):
        ctx.volume = volume
        ctx.save_for_backward(weights)
        with torch.no_grad():
            if volume.cache is None and volume.totals is not None:
                return volume.sparse_weighted_sum(weights)
            total = torch.cat([contract_pixels(prob, weights[sl]) for sl, prob in volume.cached_probs()])
            if volume.held:  # read once: dropped before the later scales' loss tensors exist
                volume.cache, volume.held = None, False
            return total

    @staticmethod
    def backward(ctx, g_total: Tensor):
        (weights,) = ctx.saved_tensors
        ctx.volume.pending.append((g_total, weights))
        return torch.zeros((), dtype=g_total.dtype, device=g_total.device), None, None


def volume_head(x_padded: Tensor, weight: Tensor, bias: Tensor, bins: Tensor, compiled: bool = False, keep: bool | None = None) -> tuple[Tensor, Volume]:
    """Fused head: ``(disp (B, 1, H, W), Volume)`` from reflection-padded features
    ``(B, C, H + 2, W + 2)``, the 3×3 logits convolution ``weight (N, C, 3, 3)``, ``bias (N,)`` (the
    temperature already applied) and bins ``(B, N)``. ``compiled``: for channels-last features, the
    arithmetic between the convolution and its backward (softmax + soft-argmax per chunk; the
    bracket times ``P``) through ``torch.compile`` (:func:`fused_forward_chunk`,
    :func:`fused_logits_grad`; the same values to float32 round-off; eager if compiling fails).
    ``keep`` (the staged backward of :mod:`depthbins.losses.staged`, whose backward follows within the
    same scale's loss): ``True`` keeps the forward's chunks until the backward whatever their size;
    ``False`` keeps a volume up to :data:`CACHE_BYTES` and recomputes a larger one without holding it
    for the occupancy (staged, the scale's loss is the step's peak, and a held volume sits on it);
    ``None`` (one backward over the step): :data:`CACHE_BYTES` and :data:`HOLD_FOR_OCCUPANCY`."""
    if x_padded.dim() != 4 or weight.dim() != 4 or weight.shape[1] != x_padded.shape[1]:
        raise ValueError(f"features {tuple(x_padded.shape)} do not fit the logits convolution {tuple(weight.shape)}")
    if bins.shape != (x_padded.shape[0], weight.shape[0]):
        raise ValueError(f"bins {tuple(bins.shape)} do not match {x_padded.shape[0]} images and {weight.shape[0]} bins")
    box: list = []
    disp, token = _VolumeHead.apply(x_padded, weight, bias, bins, box, bool(compiled), keep)
    volume = box[0]
    volume.token = token
    return disp, volume
