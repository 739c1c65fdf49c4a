# @package _global_
# Stereo (S, Monodepth2's --use_stereo --frame_ids 0): the other camera's frame only, warped with the
# fixed stereo transform (baseline 0.54 m / 5.4 = 0.1); no pose net. Metric scale: evaluated with
# scale_factor 5.4 and no median scaling (Monodepth2's --eval_stereo).
data:
  stereo: true
  frame_offsets: [0]
model:
  eval_median_scaling: false
  eval_scale_factor: 5.4
  metric: false            # metres only after the x5.4 (KITTI's baseline): eval's scaling=stereo
