# @package _global_
# Table 1: SID, 32 bins, plain softmax, no uniformizing. Paper: AbsRel 0.125.
defaults:
  - _paper
  - override /discretization: sid
bins: 32
temperature: 1.0
loss:
  uniformizing_weight: 0.0
tags: [table1, sid]
