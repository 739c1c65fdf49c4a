# Per-pixel bins (src/depthbins/discretization/per_pixel.py): the probability estimator with the
# sharpening temperature, bins that every pixel places from the decoder's features, and soft-argmax.
_target_: depthbins.discretization.PerPixelBinsHead
_partial_: true
num_bins: ${bins}
temperature: ${temperature}
placement: edges      # edges (normalised cumulative widths, as ADDV) | centers (the middle of each width, as AdaBins)
logits_init: default
logits_kernel: 3   # the logits conv: 3 (reflection-padded 3x3, as Monodepth2's dispconv) | 1: the paper says "convolutional kernels"
