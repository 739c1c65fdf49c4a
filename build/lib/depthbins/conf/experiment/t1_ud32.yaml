# @package _global_
# Table 1: UD, 32 bins. Plain softmax and no uniformizing (the paper's training strategies are ADDV's). Paper: AbsRel 0.125.
defaults:
  - _paper
  - override /discretization: ud
bins: 32
temperature: 1.0
loss:
  uniformizing_weight: 0.0
tags: [table1, ud]
