# @package _global_
# Table 2 row addv32_no_uniformizing (experiment/t2_addv32_no_uniformizing.yaml) at the main job's scale (experiment/_mini.yaml).
defaults:
  - t2_addv32_no_uniformizing
  - _mini
