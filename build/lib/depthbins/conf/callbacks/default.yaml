# Checkpoints (src/depthbins/lightning/checkpointing.py):
#  - last.ckpt: the full state (weights, optimiser, loops, data position), always the newest —
#    every step checkpoint, every epoch end, the end of training and on pre-emption (SIGTERM/INT/USR1);
#    written by one owner, so there is never a last-v1.ckpt;
#  - step_*.ckpt: full state every 500 steps, the 3 newest kept (resume falls back to them when
#    last.ckpt is damaged);
#  - epoch_*-step_*.ckpt: weights only (depthbins-eval, notebooks), ~1/3 of a full file;
#    callbacks.epoch_checkpoint.save_weights_only=false keeps their optimiser state too.
last_checkpoint:
  _target_: depthbins.lightning.checkpointing.LastCheckpoint
  dirpath: ${paths.output_dir}/checkpoints
  every_n_train_steps: 500
step_checkpoint:
  _target_: lightning.pytorch.callbacks.ModelCheckpoint
  dirpath: ${paths.output_dir}/checkpoints
  filename: "step_{step:08d}"
  every_n_train_steps: ${callbacks.last_checkpoint.every_n_train_steps}
  save_top_k: 3
  monitor: step
  mode: max
  save_last: false
  auto_insert_metric_name: false
epoch_checkpoint:
  _target_: lightning.pytorch.callbacks.ModelCheckpoint
  dirpath: ${paths.output_dir}/checkpoints
  filename: "epoch_{epoch:03d}-step_{step:08d}"   # a max_steps stop ends an epoch early: the step tells
  every_n_epochs: 1
  save_on_train_epoch_end: true
  save_top_k: -1
  monitor: null
  save_last: false
  save_weights_only: true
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
