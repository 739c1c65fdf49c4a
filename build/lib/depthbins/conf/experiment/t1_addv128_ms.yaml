# @package _global_
# t1_addv128 trained with mono + stereo (MS) supervision (Monodepth2's Table 1 has M, S and MS rows).
defaults:
  - t1_addv128
  - override /supervision: ms
tags: [table1, ms]
