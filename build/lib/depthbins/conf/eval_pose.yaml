# depthbins-eval-pose ckpt_path=<file.ckpt> data.root=<kitti odometry> data.split_dir=<odom splits> sequence=9
defaults:
  - _self_
  - data: kitti_odom
  - override hydra/job_logging: none
  - override hydra/hydra_logging: none

ckpt_path: ???
sequence: 9              # 9 or 10: the sequences Monodepth2 reports (test_files_09.txt, test_files_10.txt)
batch_size: 12
num_workers: 2
device: auto

data:
  root: ???
  split_dir: ???

hydra:
  output_subdir: null
  run:
    dir: .
