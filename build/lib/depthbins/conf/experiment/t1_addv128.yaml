# @package _global_
# Table 1: ADDV, 128 bins. Paper: AbsRel 0.119.
defaults:
  - _paper
  - override /discretization: addv
bins: 128
temperature: 0.5
loss:
  uniformizing_weight: 1.0
tags: [table1, addv]
