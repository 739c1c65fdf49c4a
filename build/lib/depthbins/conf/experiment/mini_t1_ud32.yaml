# @package _global_
# Table 1 row ud32 (experiment/t1_ud32.yaml) at the main job's scale (experiment/_mini.yaml).
defaults:
  - t1_ud32
  - _mini
