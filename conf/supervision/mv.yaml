# @package _global_
# Monocular + velocity (MV, PackNet-SfM's weak velocity supervision): the temporal neighbours -1 and
# +1 as in M, and the pose net's translations held to the metres the vehicle moved between the frames
# (KITTI raw's oxts/, odometry's poses/, a folder's poses.txt or speed.csv; src/depthbins/data/motion.py).
# The depth is then metric: evaluated without median scaling (depthbins-eval scaling=none), and
# depthbins-predict writes metres. Every drive must have its motion: one without is refused at set-up.
data:
  stereo: false
  frame_offsets: [0, -1, 1]
  motion: true
loss:
  velocity_weight: 0.5       # L_v in the network's units, which the tracked scale makes metres (docs/metric_depth.md: why not PackNet's 0.05)
  velocity_scale: tracked    # one tracked scalar turns the network's units into metres (network: PackNet's literal reading; src/depthbins/losses/velocity.py)
model:
  eval_median_scaling: false
  eval_scale_factor: 1.0
  metric: true
