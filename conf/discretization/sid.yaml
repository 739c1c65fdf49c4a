# SID: fixed bins uniform in log depth over the network's range (min_depth-max_depth, conf/train.yaml;
# DepthNet hands it to the head) (DORN), in normalised disparity.
_target_: depthbins.discretization.SpacingIncreasingHead
_partial_: true
num_bins: ${bins}
temperature: ${temperature}
endpoints: inclusive
logits_init: default   # zero: an exactly uniform start (docs/uniformizing.md)
logits_kernel: 3   # the logits conv: 3 (reflection-padded 3x3, as Monodepth2's dispconv) | 1: the paper says "convolutional kernels"
