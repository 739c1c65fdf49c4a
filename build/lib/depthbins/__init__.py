"""depthbins: self-supervised monocular depth with discretised disparity heads.

The package follows the paper's structure (Ren, *Adaptive Discrete Disparity Volume for
Self-supervised Monocular Depth Estimation*):

- :mod:`depthbins.geometry` — cameras, poses and view synthesis (Sec. 3.1, the warping operator φ);
- :mod:`depthbins.discretization` — the output heads: continuous, UD, SID, ADDV (Sec. 3.2, Eqs. 4–6, 11);
- :mod:`depthbins.losses` — photometric (Eqs. 1–2), smoothness (Eq. 3), uniformizing (Eqs. 7–9),
  and their combination (Eq. 10);
- :mod:`depthbins.networks` — ResNet encoder, Monodepth2 depth decoder, pose decoder.
"""

__version__ = "0.1.0"
