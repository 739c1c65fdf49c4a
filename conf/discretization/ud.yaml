# UD: fixed bins uniform in normalised disparity (space=depth: uniform in metres over the
# network's range, DORN's UD; DepthNet hands the range to the head).
_target_: depthbins.discretization.UniformHead
_partial_: true
num_bins: ${bins}
temperature: ${temperature}
space: disparity
endpoints: inclusive      # linspace(0, 1, N); upper = n/N (ADDV with equal widths); center
logits_init: default   # zero: an exactly uniform start (docs/uniformizing.md)
logits_kernel: 3   # the logits conv: 3 (reflection-padded 3x3, as Monodepth2's dispconv) | 1: the paper says "convolutional kernels"
