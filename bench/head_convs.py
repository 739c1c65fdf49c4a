"""The discrete head's logits convolution, one image at each scale of 416x128 (the per-image stages'
shapes: C = 16, 32, 64, 128 decoder channels, N = 32 and 128 bins, channels-last, reflection-padded
input, no padding), its three passes each timed several ways in isolation (allocator tuned, 2
threads, the median of 15 calls after one, ``timing.median_call_time``):

- forward: oneDNN's convolution against the im2col copy and one matrix product (whose output is
  the channels-last logits);
- input gradient: oneDNN's backward-data (the head's route) against the same gradient as a forward
  convolution of the zero-padded gradient with the flipped, transposed weight (``conv2d`` padding 2,
  or an explicit pad first) and ``conv_transpose2d``;
- weight gradient: ``volume.conv3x3_weight_grad`` (the head's route: the im2col copy, the product
  over 4 pixel blocks, the bias's sum) against its parts — the copy alone, and the product alone as
  ``colsᵀ G`` or ``Gᵀ cols`` over k = 1 … 32 pixel blocks.

GFLOP/s is 2·h·w·9C·N over the time (a pass's arithmetic; about 185 is what oneDNN's forward reaches
here, near the two cores' AVX2 peak). Prints figures; asserts only that each alternative computes the
same values.

    python bench/head_convs.py
"""

from __future__ import annotations

from depthbins.app.perf import tune_allocator

tune_allocator()
import torch  # noqa: E402
import torch.nn.functional as F  # noqa: E402

from depthbins.discretization.volume import conv3x3_weight_grad, im2col_view  # noqa: E402
from timing import median_call_time  # noqa: E402  (bench/, beside this file)

H, W = 128, 416
CHANNELS = {0: 16, 1: 32, 2: 64, 3: 128}


def ms(fn, calls: int = 15) -> float:
    return 1e3 * median_call_time(fn, calls)


def main() -> None:
    torch.manual_seed(0)
    for N in (32, 128):
        for s in range(4):
            h, w, c = H >> s, W >> s, CHANNELS[s]
            gflop = 2 * h * w * 9 * c * N / 1e9
            x = torch.randn(1, c, h + 2, w + 2).contiguous(memory_format=torch.channels_last)
            g = torch.randn(1, N, h, w).contiguous(memory_format=torch.channels_last)
            weight, bias = torch.randn(N, c, 3, 3), torch.randn(N)
            w_mat = weight.permute(0, 2, 3, 1).reshape(N, 9 * c).t().contiguous()  # (9C, N)
            flipped = weight.flip(2, 3).transpose(0, 1).contiguous()  # (C, N, 3, 3)

            def im2col():
                return im2col_view(x).reshape(h * w, 9 * c)

            def forward_product():
                return torch.addmm(bias, im2col(), w_mat)

            def backward_data():
                return torch.ops.aten.convolution_backward(g, x, weight, [N], [1, 1], [0, 0], [1, 1], False, [0, 0], 1, [True, False, False])[0]

            def as_forward():
                return F.conv2d(g, flipped, padding=2)

            def padded_forward():
                return F.conv2d(F.pad(g, (2, 2, 2, 2)).contiguous(memory_format=torch.channels_last), flipped)

            def transposed():
                return F.conv_transpose2d(g, weight)

            reference = F.conv2d(x, weight, bias)
            assert torch.allclose(forward_product(), reference.permute(0, 2, 3, 1).reshape(h * w, N), atol=1e-3, rtol=1e-3)
            g_x = backward_data()
            for alt in (as_forward, padded_forward, transposed):
                assert torch.allclose(alt(), g_x, atol=1e-2, rtol=1e-3), alt.__name__
            t = ms(lambda: F.conv2d(x, weight, bias))
            print(f"N={N} scale {s} ({1e3 * gflop:.0f} MFLOP a pass)")
            print(f"  forward   oneDNN {t:6.2f} ms ({gflop / t * 1e3:3.0f} GFLOP/s)   im2col + product {ms(forward_product):6.2f}"
                  f" (the copy {ms(im2col):.2f})")
            t = ms(backward_data)
            print(f"  input     oneDNN backward-data {t:6.2f} ms ({gflop / t * 1e3:3.0f} GFLOP/s)   conv2d padding 2 {ms(as_forward):6.2f}"
                  f"   pad + conv2d {ms(padded_forward):6.2f}   conv_transpose2d {ms(transposed):6.2f}")
            cols, gm = im2col(), g.permute(0, 2, 3, 1).reshape(h * w, N)
            t = ms(lambda: conv3x3_weight_grad(g, x, True))
            parts = []
            for k in (1, 2, 4, 8, 16, 32):
                r = h * w // k
                if k == 1:
                    a, b = ms(lambda: cols.t() @ gm), ms(lambda: gm.t() @ cols)
                else:
                    a = ms(lambda: torch.bmm(cols.view(k, r, 9 * c).transpose(1, 2), gm.view(k, r, N)).sum(0))
                    b = ms(lambda: torch.bmm(gm.view(k, r, N).transpose(1, 2), cols.view(k, r, 9 * c)).sum(0))
                parts.append(f"k={k} {a:.2f}/{b:.2f}")
            print(f"  weight    head's route {t:6.2f} ms ({gflop / t * 1e3:3.0f} GFLOP/s)   the product alone, colsᵀG/Gᵀcols: " + "  ".join(parts),
                  flush=True)


if __name__ == "__main__":
    main()
