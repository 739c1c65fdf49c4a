# @package _global_
# Table 2: ADDV, 64 bins, u + s. Paper: AbsRel 0.121, RMSE 4.840, d1 0.860.
defaults:
  - _paper
  - override /discretization: addv
bins: 64
temperature: 0.5
loss:
  uniformizing_weight: 1.0
tags: [table2, bins]
