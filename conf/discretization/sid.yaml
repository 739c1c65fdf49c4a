# SID: fixed bins uniform in log depth over [0.1, 100] m (DORN), in normalised disparity.
_target_: depthbins.discretization.SpacingIncreasingHead
_partial_: true
num_bins: ${bins}
temperature: ${temperature}
endpoints: inclusive
