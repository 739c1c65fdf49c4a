defaults:
  - default
accelerator: gpu
devices: 1
benchmark: true
