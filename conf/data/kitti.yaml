# KITTI raw in its own layout, with Monodepth2-format split files.
#   depthbins-train data=kitti data.root=/data/kitti_raw data.split_dir=/data/splits/eigen_zhou
# The split folder holds train_files.txt, val_files.txt and, for testing, test_files.txt
# (the Eigen test list) with gt_depths.npz (depthbins-export-gt writes it).
_target_: depthbins.data.datamodule.KittiDataModule
root: ???
split_dir: ???
height: 128
width: 416
frame_offsets: [0, -1, 1]
layout: raw              # raw (KITTI raw) | odometry (data=kitti_odom)
stereo: false            # true: the other camera's frame as a source (S with frame_offsets=[0], MS with [0, -1, 1])
batch_size: 12            # the paper gives none; Monodepth2's default
eval_batch_size: null
num_workers: 4
pin_memory: true
persistent_workers: true
img_ext: jpg              # Monodepth2's converted JPEGs (png for KITTI's originals)
resampler: exact          # exact = Monodepth2's chained PIL LANCZOS; fast = OpenCV INTER_AREA
intrinsics: averaged      # averaged = Monodepth2's K; per_drive = P_rect_02/03 of each date
cache_dir: null           # e.g. /fast/disk/depthbins_cache: resized pyramids on disk, epochs 2+ skip decoding (~210 KB/image)
num_scales: 4
source_scales: [0]        # [0, 1, 2, 3] with loss.v1_multiscale=true
val_depth_gt: true
depth_gt_shape: [375, 1242]
limit_train: null
limit_val: null
drop_last: true
seed: ${seed}
synth: null
motion: false             # true: each sample carries the metres the camera moved (raw: oxts/, odometry: poses/); supervision=mv sets it
