# Per-pixel bins (src/depthbins/discretization/per_pixel.py): the probability estimator with the
# sharpening temperature, bins that every pixel places from the decoder's features, and soft-argmax.
_target_: depthbins.discretization.PerPixelBinsHead
_partial_: true
num_bins: ${bins}
temperature: ${temperature}
placement: edges      # edges (normalised cumulative widths, as ADDV) | centers (the middle of each width, as AdaBins)
logits_init: default
