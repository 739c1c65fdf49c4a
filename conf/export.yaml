# depthbins-export ckpt_path=<file.ckpt> format=onnx|torchscript output=<file> (src/depthbins/app/export.py)
defaults:
  - _self_
  - override hydra/job_logging: none
  - override hydra/hydra_logging: none

ckpt_path: ???
format: onnx             # onnx (dynamic batch; outputs disp, and prob, bins, entropy, std for discrete heads) | torchscript
output: null             # default: <checkpoint stem>.onnx / .pt beside the checkpoint
height: null             # default: the training resolution
width: null
opset: 18
check: true              # onnx: compare onnxruntime's outputs with the eager model's (needs onnxruntime)
force: false             # replace an existing file

hydra:
  output_subdir: null
  run:
    dir: .
