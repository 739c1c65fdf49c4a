# @package _global_
# ADDV-32 with the paper's alpha3=1, tau=0.5 and |.| rounded off within 1/N of 0 (smooth_abs): the
# option that let the literal configuration learn from scratch (docs/uniformizing.md).
defaults:
  - t1_addv32
  - _mini
loss:
  uniformizing_norm: smooth_abs
