# @package _global_
# The offline main job (bare `depthbins-train`, `make train`): ADDV-32 with sharpening (tau=0.5) and
# uniformizing (alpha3=1) on the synthetic KITTI-format data, a few CPU minutes from scratch - the
# same recipe as the mini reproduction's rows (experiment/_mini.yaml says where it differs from the
# paper and why):
#  - no ImageNet weights (offline), 64x192, batch 4, 3 epochs (516 steps): CPU minutes, not GPU days;
#  - Adam lr 1e-4, the paper's. (An earlier main job used 5e-4; on a KITTI-format set it had never
#    seen, the continuous head pinned its disparity at the floor there: docs/uniformizing.md);
#  - the uniformizing loss with the *squared* norm: from scratch the literal |.| holds the volume at
#    uniform (constant disparity, test AbsRel = the constant-depth predictor's); the squared norm
#    learns the scene (docs/uniformizing.md has the measured gradients and curves).
defaults:
  - _mini
# a CSV log beside the wandb run, for a learning curve without any dashboard
logger:
  csv:
    _target_: lightning.pytorch.loggers.CSVLogger
    save_dir: ${paths.output_dir}
    name: csv
    version: ""
