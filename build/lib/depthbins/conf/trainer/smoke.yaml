# A few steps, to check a configuration end to end.
defaults:
  - cpu
max_epochs: 1
max_steps: 2
limit_val_batches: 1
limit_test_batches: 2
log_every_n_steps: 1
