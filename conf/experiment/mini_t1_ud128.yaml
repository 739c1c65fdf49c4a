# @package _global_
# Table 1 row ud128 (experiment/t1_ud128.yaml) at the main job's scale (experiment/_mini.yaml).
defaults:
  - t1_ud128
  - _mini
