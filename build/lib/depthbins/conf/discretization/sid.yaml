# SID: fixed bins uniform in log depth over [0.1, 100] m (DORN), in normalised disparity.
_target_: depthbins.discretization.SpacingIncreasingHead
_partial_: true
num_bins: ${bins}
temperature: ${temperature}
endpoints: inclusive
logits_init: default   # zero: an exactly uniform start (docs/uniformizing.md)
min_depth: ${min_depth}
max_depth: ${max_depth}
