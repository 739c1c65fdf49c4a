# @package _global_
# Table 2 row addv64 (experiment/t2_addv64.yaml) at the main job's scale (experiment/_mini.yaml).
defaults:
  - t2_addv64
  - _mini
