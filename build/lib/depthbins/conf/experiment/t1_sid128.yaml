# @package _global_
# Table 1: SID, 128 bins. Paper: AbsRel 0.123.
defaults:
  - _paper
  - override /discretization: sid
bins: 128
temperature: 1.0
loss:
  uniformizing_weight: 0.0
tags: [table1, sid]
