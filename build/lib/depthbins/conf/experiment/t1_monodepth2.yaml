# @package _global_
# Table 1: Monodepth2 baseline (continuous sigmoid head). Paper: AbsRel 0.128, RMSE 5.137.
defaults:
  - _paper
  - override /discretization: continuous
tags: [table1, monodepth2]
