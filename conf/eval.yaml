# depthbins-eval ckpt_path=<file.ckpt> [data=kitti data.root=… data.split_dir=…]
defaults:
  - _self_
  - paths: default
  - hydra: default
  - data: synthetic
  - override hydra/job_logging: none

task_name: eval
seed: 0
ckpt_path: ???
post_process: false       # Monodepth2's flip post-processing
# How predictions meet the ground truth: median (per-image median ratio, monocular M), none (metres
# as predicted: supervision=mv), stereo (x5.4, no median: S, MS); null = as the checkpoint was trained.
# Without median scaling the median-scaled row is printed beside, and the median ratio is a diagnostic.
scaling: null
median_scaling: null      # the older pair of keys (scaling= says it in one): null = as trained; true | false
scale_factor: null        # null: as trained (5.4 for stereo-trained models); a number overrides
fast_inference: true      # BatchNorm folded + channels-last copy of the depth net: same outputs (1e-6), faster
precision: 32-true        # bf16-mixed: faster on CPUs/GPUs with bf16 units; the metrics move by bf16 round-off
# AUSE/AURG (Poggi et al. 2020) of uncertainty sources, and calibration in metres for those that are
# a distribution over depth: auto = the volume's (entropy, std, depth_std) for a discrete head, plus
# the trained ones the checkpoint has (log, self: its sigma; drop: dropout passes) and boot with an
# ensemble; none; all; or names, e.g. [entropy,post] (post: the flip difference, every head, a second
# forward pass; snap, boot+log, ...). src/depthbins/uncertainty/sources.py
uncertainty: auto
# the drop source's passes with the decoder's dropout on (Poggi et al.: 8)
drop_samples: 8
# boot / snap sources: the ensemble's other members (ckpt_path is the first), e.g.
# ensemble=[runs/seed1/checkpoints/last.ckpt,runs/seed2/checkpoints/last.ckpt] uncertainty=boot
ensemble: null
# Monodepth2's disps.npy (N x h x w scaled disparity at the network's resolution, as --save_pred_disps)
# and one uncertainty_<source>.npy per source, beside metrics.json, for external evaluators
save_predictions: false
