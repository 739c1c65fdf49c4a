# Your own footage: <root>/<sequence>/<frame>.{jpg,png} with <root>/<sequence>/cam.txt (3x3 K in
# the stored images' pixels) or one <root>/intrinsics.yaml (fx, fy, cx, cy, width, height,
# optional distortion). src/depthbins/data/folder/ says the rules; the README has the three commands (docs/data.md the options).
#   depthbins-prepare-video input=drive.mp4 output=/data/mine fps=10 fx=… fy=… cx=… cy=…
#   depthbins-train data=folder data.root=/data/mine
# Validation has no depth ground truth: val/photometric (and a constant-depth predictor's
# val/const_photometric, which the health guard compares) instead of the Eigen metrics.
_target_: depthbins.data.folder.datamodule.FolderDataModule
root: ???
split_dir: null           # optional: train_files.txt / val_files.txt with '<sequence> <position> l' lines
val_sequences: null       # e.g. [drive_07]; default: the last ceil(val_fraction x n) sequences by name
val_fraction: 0.1         # with one sequence: its last 10 % of frames
crop: none                # none: resize to height x width (K scaled per axis) | center: crop to the aspect first
img_exts: [jpg, jpeg, png]
height: 128
width: 416
frame_offsets: [0, -1, 1]
stereo: false             # one camera
batch_size: 12
eval_batch_size: null
num_workers: 4
pin_memory: true
persistent_workers: true
resampler: fast           # exact = Monodepth2's chained PIL LANCZOS (KITTI's published numbers); fast = OpenCV INTER_AREA
cache_dir: null           # resized (and undistorted) pyramids on disk: epochs 2+ skip decoding
num_scales: 4
source_scales: [0]
limit_train: null
limit_val: null
drop_last: true
seed: ${seed}
motion: false             # true: each sequence's poses.txt or speed.csv gives the metres moved (supervision=mv sets it)
