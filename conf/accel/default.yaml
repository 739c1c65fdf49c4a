# How a training step executes, apart from what the paper and its ablations choose (conf/loss/,
# conf/model/, conf/discretization/): none of these keys changes the function the step computes
# beyond float round-off. What each costs and buys is measured by `make bench` (bench/README.md).
compile: false        # the photometric error (SSIM + L1), the sampling grid and the discrete heads' softmax + soft-argmax through torch.compile (eager if compiling fails)
channels_last: true   # both networks on channels-last weights and activations (oneDNN's faster layout on CPUs; tensor cores on GPUs)
fused_adam: true      # Adam as one fused kernel over all parameters instead of its per-tensor loop
staging: auto         # the backward in stages (src/depthbins/staging.py): auto | images | scales | off (one backward over the whole step)
