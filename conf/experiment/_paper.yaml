# @package _global_
# The paper's training setup (Sec. 4.1), shared by every t1_* / t2_* row. Use it with KITTI:
#   depthbins-train data=kitti data.root=… data.split_dir=… experiment=t1_addv32
# 416x128 JPEGs, ResNet-18 from ImageNet, Adam 1e-4 -> 1e-5 after 15 of 20 epochs, flips and colour
# jitter, alpha1=0.85, alpha2=1e-3 (loss/default), alpha3=1, tau=0.5. Batch 12: the paper gives none.
data:
  height: 128
  width: 416
  batch_size: 12
  resampler: exact
model:
  depth_net:
    pretrained: true
epochs: 20                   # read by the trainer groups (trainer/default.yaml): trainer=smoke still means 2 steps
loss:
  uniformizing_norm: abs     # the literal reading of ||.|| on a scalar (see losses/uniformizing.py)
accel:
  compile: true              # hours-long runs: the photometric error and sampling grid through torch.compile (same numbers)
