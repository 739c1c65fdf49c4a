# @package _global_
# Monocular (M): the temporal neighbours -1 and +1, poses from the pose net, median-scaled evaluation.
data:
  stereo: false
  frame_offsets: [0, -1, 1]
model:
  eval_median_scaling: true
  eval_scale_factor: 1.0
  metric: false
