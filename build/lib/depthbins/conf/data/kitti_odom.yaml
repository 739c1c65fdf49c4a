# KITTI odometry in its own layout (sequences/<nn>/image_2|3, calib.txt, poses/<nn>.txt) with
# Monodepth2's odom split files (<sequence> <frame> <l|r>; test_files_09.txt, test_files_10.txt):
#   depthbins-train data=kitti_odom data.root=/data/kitti_odom data.split_dir=/data/splits/odom
#   depthbins-eval-pose ckpt_path=… data=kitti_odom data.root=… data.split_dir=… sequence=9
# No depth ground truth: validation has no Eigen metrics, and there is no depth test list.
defaults:
  - kitti
  - _self_

layout: odometry
img_ext: png
val_depth_gt: false
