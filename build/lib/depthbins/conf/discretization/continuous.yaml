# Monodepth2's sigmoid disparity head (the Table 1 baseline). bins/temperature do not apply.
_target_: depthbins.discretization.ContinuousHead
_partial_: true
