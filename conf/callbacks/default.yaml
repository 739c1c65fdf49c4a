step_checkpoint:
  _target_: lightning.pytorch.callbacks.ModelCheckpoint
  dirpath: ${paths.output_dir}/checkpoints
  filename: "step_{step:08d}"
  every_n_train_steps: 500
  save_top_k: 3
  monitor: step
  mode: max
  save_last: true
  auto_insert_metric_name: false
epoch_checkpoint:
  _target_: lightning.pytorch.callbacks.ModelCheckpoint
  dirpath: ${paths.output_dir}/checkpoints
  filename: "epoch_{epoch:03d}"
  every_n_epochs: 1
  save_on_train_epoch_end: true
  save_top_k: -1
  monitor: null
  save_last: true           # last.ckpt is always the newest state, step or epoch end
  auto_insert_metric_name: false
lr_monitor:
  _target_: lightning.pytorch.callbacks.LearningRateMonitor
  logging_interval: step
progress_bar:
  _target_: lightning.pytorch.callbacks.TQDMProgressBar
  refresh_rate: 1
visualize:
  _target_: depthbins.lightning.callbacks.DepthVisualizer
  every_n_steps: 500
  num_frames: 2
