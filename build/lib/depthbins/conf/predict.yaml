# depthbins-predict ckpt_path=<file.ckpt> input=<image | folder | video> [output_dir=<folder>]
defaults:
  - _self_
  - override hydra/job_logging: none
  - override hydra/hydra_logging: none

ckpt_path: ???
input: ???
output_dir: null          # default: <input>_depth next to the input
force: false              # replace existing outputs
device: auto
video_stride: 1           # every n-th frame of a video

hydra:
  output_subdir: null
  run:
    dir: .
