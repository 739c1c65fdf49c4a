# @package _global_
# Table 2 row addv32_no_both (experiment/t2_addv32_no_both.yaml) at the main job's scale (experiment/_mini.yaml).
defaults:
  - t2_addv32_no_both
  - _mini
