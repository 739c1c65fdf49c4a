# @package _global_
# Table 2: ADDV, 32 bins, u + s (same as t1_addv32). Paper: AbsRel 0.119, RMSE 4.922, d1 0.864.
defaults:
  - _paper
  - override /discretization: addv
bins: 32
temperature: 0.5
loss:
  uniformizing_weight: 1.0
tags: [table2, bins]
