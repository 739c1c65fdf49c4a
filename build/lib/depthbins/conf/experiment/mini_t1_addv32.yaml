# @package _global_
# Table 1 row addv32 (experiment/t1_addv32.yaml) at the main job's scale (experiment/_mini.yaml).
defaults:
  - t1_addv32
  - _mini
