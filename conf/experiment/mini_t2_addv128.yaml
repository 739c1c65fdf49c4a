# @package _global_
# Table 2 row addv128 (experiment/t2_addv128.yaml) at the main job's scale (experiment/_mini.yaml).
defaults:
  - t2_addv128
  - _mini
