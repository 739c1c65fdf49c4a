# @package _global_
# Table 2 row addv16 (experiment/t2_addv16.yaml) at the main job's scale (experiment/_mini.yaml).
defaults:
  - t2_addv16
  - _mini
