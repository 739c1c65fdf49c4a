# DistributedDataParallel: 2 processes (gloo on CPU, NCCL on GPUs). Inside a Hydra multirun the
# entry point rebuilds the children's command from the job's own overrides (see cli/train.py).
defaults:
  - default
strategy: ddp
devices: 2
