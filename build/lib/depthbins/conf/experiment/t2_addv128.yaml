# @package _global_
# Table 2: ADDV, 128 bins, u + s. Paper: AbsRel 0.119, RMSE 4.892, d1 0.866.
defaults:
  - _paper
  - override /discretization: addv
bins: 128
temperature: 0.5
loss:
  uniformizing_weight: 1.0
tags: [table2, bins]
