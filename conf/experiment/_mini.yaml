# @package _global_
# The CPU-scale reproduction of Tables 1 and 2 (docs/results.md, `make mini-tables`): every mini_*
# row is its t1_*/t2_* row - the method (strategy, bins, tau, alpha3) unchanged - at the main job's
# scale instead of the paper's (experiment/_paper.yaml): the embedded synthetic data at 64x192, no
# ImageNet weights (offline), batch 4, 3 epochs (516 steps). Two choices differ from _paper on
# purpose, both measured in docs/uniformizing.md:
#  - Adam lr 1e-4 (the paper's), constant over the 3 epochs;
#  - the uniformizing loss with the squared norm: from scratch the literal |.| holds the volume at
#    uniform (test AbsRel = the constant-depth predictor's). mini_t1_addv32_abs is the literal row.
data:
  height: 64
  width: 192
  batch_size: 4
  resampler: fast
model:
  depth_net:
    pretrained: false
  optimizer:
    lr: 1.0e-4
epochs: 3                    # read by the trainer groups (trainer/default.yaml): trainer=smoke still means 2 steps
loss:
  uniformizing_norm: squared
