# @package _global_
# Table 1: ADDV, 32 bins, uniformizing (alpha3=1) and sharpening (tau=0.5). Paper: AbsRel 0.119.
defaults:
  - _paper
  - override /discretization: addv
bins: 32
temperature: 0.5
loss:
  uniformizing_weight: 1.0
tags: [table1, addv]
