# @package _global_
# Table 2: ADDV-32 with uniformizing, without sharpening (tau=1). Paper: no figures (the row is empty).
defaults:
  - _paper
  - override /discretization: addv
bins: 32
temperature: 1.0
loss:
  uniformizing_weight: 1.0
tags: [table2, ablation]
