# @package _global_
# Table 1 row addv128 (experiment/t1_addv128.yaml) at the main job's scale (experiment/_mini.yaml).
defaults:
  - t1_addv128
  - _mini
