# @package _global_
# t1_sid128 trained with stereo (S) supervision (Monodepth2's Table 1 has M, S and MS rows).
defaults:
  - t1_sid128
  - override /supervision: s
tags: [table1, s]
