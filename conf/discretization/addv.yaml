# ADDV (paper Sec. 3.2): probability estimator with sharpening temperature + adaptive bins generator.
_target_: depthbins.discretization.AdaptiveBinsHead
_partial_: true
num_bins: ${bins}
temperature: ${temperature}
hidden_activation: none   # literal reading; elu|relu between the bins generator's conv and pooling
logits_init: default   # zero: an exactly uniform start (docs/uniformizing.md)
logits_kernel: 3   # the logits conv: 3 (reflection-padded 3x3, as Monodepth2's dispconv) | 1: the paper says "convolutional kernels"
