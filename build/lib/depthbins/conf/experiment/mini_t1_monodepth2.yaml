# @package _global_
# Table 1 row monodepth2 (experiment/t1_monodepth2.yaml) at the main job's scale (experiment/_mini.yaml).
defaults:
  - t1_monodepth2
  - _mini
