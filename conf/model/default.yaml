# The LightningModule and what it holds. ImageNet weights are off for the offline main job; the
# paper's experiment files turn them on.
_target_: depthbins.lightning.module.DepthModule
depth_net:
  _target_: depthbins.networks.DepthNet
  head: ${discretization}
  num_layers: 18
  pretrained: false
  scales: [0, 1, 2, 3]
  weights_path: null
  min_depth: ${min_depth}
  max_depth: ${max_depth}
  sigma: null        # a per-pixel sigma at every scale (exp | softplus): trained_uncertainty=log|self set it
  dropout: 0.0       # the decoder's dropout (trained_uncertainty=drop: 0.2)
pose_net:
  _target_: depthbins.networks.PoseNet
  num_layers: ${model.depth_net.num_layers}
  pretrained: ${model.depth_net.pretrained}
  weights_path: ${model.depth_net.weights_path}
objective: ${loss}
optimizer:
  _target_: torch.optim.Adam
  _partial_: true
  lr: 1.0e-4
  fused: ${accel.fused_adam}   # an execution choice (conf/accel/)
scheduler:
  _target_: torch.optim.lr_scheduler.MultiStepLR
  _partial_: true
  milestones: [15]           # 1e-4 -> 1e-5 after 15 epochs (paper)
  gamma: 0.1
step_lr_at_epoch_start: false  # true: Monodepth2 on current torch (drops after 14)
augment:
  _target_: depthbins.data.augment.FrameColorJitter
  brightness: 0.2
  contrast: 0.2
  saturation: 0.2
  hue: 0.1
  p: 0.5
frame_offsets: ${data.frame_offsets}
stereo: ${data.stereo}
seed: ${seed}
monitor_every_n_steps: ${trainer.log_every_n_steps}
guard: ${guard}
channels_last: ${accel.channels_last}   # execution choices (conf/accel/)
staging: ${accel.staging}
compile: ${accel.compile}     # the discrete heads' softmax + soft-argmax (loss.compile: the photometric error)
# the uncertainty sources the test at the end of training scores (AUSE/AURG): auto = the volume's
# for a discrete head, none for the continuous one; all = every source the head has (post included,
# a second forward pass); none; or names (src/depthbins/uncertainty/sources.py)
uncertainty: auto
# the test at the end of training (supervision=s|ms: x5.4 without median scaling)
eval_median_scaling: true
eval_scale_factor: 1.0
metric: false              # the depth is in metres (supervision=mv, s, ms): recorded in the checkpoint, read by eval and predict
