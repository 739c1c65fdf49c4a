_target_: lightning.pytorch.Trainer
default_root_dir: ${paths.output_dir}
accelerator: auto
devices: 1
max_epochs: ${oc.select:epochs,20}   # an experiment sets `epochs`; a trainer group that names its own (smoke) wins
max_steps: -1
precision: 32
log_every_n_steps: 50
num_sanity_val_steps: 0
check_val_every_n_epoch: 1
deterministic: false
benchmark: false
# the DataModule's EpochSampler shards per rank and carries the resume position
use_distributed_sampler: false
