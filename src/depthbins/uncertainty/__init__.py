"""What evaluation and prediction say about a prediction's certainty, for any head: the per-pixel
uncertainty sources (:mod:`~depthbins.uncertainty.sources`) and the distributions over depth that
calibration scores (:mod:`~depthbins.uncertainty.distributions`). They read a head's output, the
probability volume among it; the heads themselves (:mod:`depthbins.discretization`) do not import them."""
