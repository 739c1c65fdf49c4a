# @package _global_
# Table 2: ADDV, 16 bins, u + s. Paper: AbsRel 0.121, RMSE 4.942, d1 0.858.
defaults:
  - _paper
  - override /discretization: addv
bins: 16
temperature: 0.5
loss:
  uniformizing_weight: 1.0
tags: [table2, bins]
