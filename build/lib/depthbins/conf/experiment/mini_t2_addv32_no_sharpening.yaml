# @package _global_
# Table 2 row addv32_no_sharpening (experiment/t2_addv32_no_sharpening.yaml) at the main job's scale (experiment/_mini.yaml).
defaults:
  - t2_addv32_no_sharpening
  - _mini
