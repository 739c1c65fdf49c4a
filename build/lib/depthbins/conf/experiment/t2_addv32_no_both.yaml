# @package _global_
# Table 2: ADDV-32 without uniformizing and sharpening. Paper: AbsRel 0.124, RMSE 5.002.
defaults:
  - _paper
  - override /discretization: addv
bins: 32
temperature: 1.0
loss:
  uniformizing_weight: 0.0
tags: [table2, ablation]
