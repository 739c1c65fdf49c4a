# @package _global_
# Table 2: ADDV-32 without uniformizing (alpha3=0), with sharpening. Paper: AbsRel 0.120.
defaults:
  - _paper
  - override /discretization: addv
bins: 32
temperature: 0.5
loss:
  uniformizing_weight: 0.0
tags: [table2, ablation]
