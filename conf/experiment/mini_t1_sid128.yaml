# @package _global_
# Table 1 row sid128 (experiment/t1_sid128.yaml) at the main job's scale (experiment/_mini.yaml).
defaults:
  - t1_sid128
  - _mini
