# The embedded default: a synthetic street dataset in KITTI raw's exact on-disk format, generated
# on first use at data.root (depthbins-synth makes it by hand). The whole real KITTI pipeline reads it.
defaults:
  - kitti
  - _self_

root: ${paths.data_dir}/synthetic_kitti
split_dir: ${data.root}/splits
height: 64
width: 192
batch_size: 8
num_workers: 1            # one loader process: the two cores go to training
resampler: fast
synth:
  drives: 10
  frames: 50
  test_drives: 2
  seed: 0
  image_scale: 0.5
  ext: jpg
  azimuth_step: 0.35    # HDL-64E at 20 Hz; ~0.6 MB per scan
