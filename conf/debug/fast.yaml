# @package _global_
# Seconds, not minutes: tiny resolution, a few steps, CSV logging.
defaults:
  - override /trainer: smoke
  - override /logger: csv
data:
  height: 64
  width: 192
  batch_size: 2
  num_workers: 0
  persistent_workers: false
callbacks:
  visualize:
    every_n_steps: 0
