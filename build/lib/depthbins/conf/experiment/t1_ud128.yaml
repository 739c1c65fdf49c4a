# @package _global_
# Table 1: UD, 128 bins. Paper: AbsRel 0.127.
defaults:
  - _paper
  - override /discretization: ud
bins: 128
temperature: 1.0
loss:
  uniformizing_weight: 0.0
tags: [table1, ud]
