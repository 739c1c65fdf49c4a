# @package _global_
# Table 2 row addv32 (experiment/t2_addv32.yaml) at the main job's scale (experiment/_mini.yaml).
defaults:
  - t2_addv32
  - _mini
