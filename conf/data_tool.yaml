# Configuration of the data commands (depthbins-synth, -check-data, -export-gt, -make-split):
# the same data group as training, so `data=kitti data.root=… data.split_dir=…` works everywhere.
defaults:
  - paths: default
  - data: synthetic
  - override hydra/job_logging: none
  - override hydra/hydra_logging: none
  - _self_

seed: 0
force: false            # export-gt / synth: allow replacing existing files
workers: 8              # check-data: decoding threads
decode: true            # check-data: decode every image (false = existence and sizes only)
variant: monodepth2     # export-gt: Monodepth2's duplicate handling, or `corrected`
format: depthbins       # export-gt: depthbins' pickle-free layout, or monodepth2 (the object array its evaluate_depth.py reads)
test_drives: []         # make-split: drive names held out as the test list
val_fraction: 0.1
test_stride: 5

hydra:
  output_subdir: null
  run:
    dir: .
