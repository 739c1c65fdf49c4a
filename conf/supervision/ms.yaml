# @package _global_
# Mono + stereo (MS, Monodepth2's --use_stereo with frame_ids 0 -1 1): temporal neighbours and the
# other camera's frame in one minimum reprojection; evaluated like S (x5.4, no median scaling).
data:
  stereo: true
  frame_offsets: [0, -1, 1]
model:
  eval_median_scaling: false
  eval_scale_factor: 5.4
  metric: false            # metres only after the x5.4 (KITTI's baseline): eval's scaling=stereo
