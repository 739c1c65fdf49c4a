# @package _global_
# ADDV-32 as the paper writes it (|.| uniformizing, alpha3=1, tau=0.5) at the main job's scale: the
# literal reading, for comparison with mini_t1_addv32's squared norm (docs/uniformizing.md).
defaults:
  - t1_addv32
  - _mini
loss:
  uniformizing_norm: abs
