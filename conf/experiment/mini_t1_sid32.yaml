# @package _global_
# Table 1 row sid32 (experiment/t1_sid32.yaml) at the main job's scale (experiment/_mini.yaml).
defaults:
  - t1_sid32
  - _mini
