# @package _global_
# The offline main job (bare `depthbins-train`, `make train`): ADDV-32 with sharpening (tau=0.5) and
# uniformizing (alpha3=1) on the synthetic KITTI-format data, a few CPU minutes from scratch.
# Where it differs from the paper (experiment/_paper.yaml), and why:
#  - no ImageNet weights (offline), 64x192 (data/synthetic), 3 epochs: CPU minutes, not GPU days;
#  - batch 4 and lr 5e-4: more, larger updates in the few hundred steps there are;
#  - the uniformizing loss with the *squared* norm. From scratch the volume starts uniform; the
#    literal |.| (and the Euclidean norm) push back on any change of the mean occupancy with a
#    constant force and held it at uniform (max probability 1/32, constant disparity) for all of
#    343 steps measured; without uniformizing, sharpening collapsed it onto one bin (the paper's
#    "model collapse"); the squared norm let it learn the scene within 120 steps.
data:
  batch_size: 4
model:
  optimizer:
    lr: 5.0e-4
loss:
  uniformizing_norm: squared
trainer:
  max_epochs: 3               # 516 steps, ~7 CPU minutes (450 steps on 40 frames/drive: test 0.67x, too little)
# a CSV log beside the wandb run, for a learning curve without any dashboard
logger:
  csv:
    _target_: lightning.pytorch.loggers.CSVLogger
    save_dir: ${paths.output_dir}
    name: csv
    version: ""
