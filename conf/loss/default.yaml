# L_final = L_p + alpha2 L_smooth + alpha3 L_u per scale, averaged over scales (paper Eq. 10).
_target_: depthbins.losses.SelfSupervisedObjective
ssim_weight: 0.85            # alpha1
smoothness_weight: 1.0e-3    # alpha2
uniformizing_weight: 1.0     # alpha3 (0 = no uniformizing; the term is still logged)
uniformizing_variant: ii     # ii = mean probability (paper's choice); i = argmax counts (no gradient)
uniformizing_norm: abs       # |.| (the L2 norm of a scalar); squared; l2 = Euclidean norm of the N-vector; smooth_abs
uniformizing_delta: null     # smooth_abs: |.| rounded within delta of 0 (null = 1/N)
uniformizing_warmup_steps: 0 # ramp alpha3 from 0 over these steps (0 = the paper's constant alpha3)
uniformizing_scope: image    # per image (ADDV's bins are per image); batch
automask: true
avg_reprojection: false
v1_multiscale: false         # true: losses at each decoder scale (set data.source_scales=[0,1,2,3])
identity_noise: 1.0e-5
align_corners: false         # Monodepth2 on current torch; true = consistent grid_sample convention
keep_maps: false
# the photometric error (SSIM + L1), the sampling grid and the discrete heads' volume arithmetic
# (softmax + soft-argmax per chunk, the backward's bracket) through torch.compile: same values to float32 round-off, a faster
# step once compiled (tens of seconds at the first step on a CPU; eager with a warning if compiling
# fails). On in the paper's experiment files (hours-long runs), off for the minutes-long jobs. At the
# main job's scale (ADDV-32, 64x192, B 4, 2 threads) the eager step has caught up: compiled / eager
# 1.03x [1.00, 1.09] with a cold compile cache (39 s of compiling) and 0.95x [0.93, 1.00] with a warm
# one (8 s), 20 rounds each (bench/main_job_compile.py, bench/records/main_job_compile.log): from -8 %
# to +6 % of the 516-step job, so the main job stays eager (an earlier eager step, 2.46 s, had made
# it pay 18 %); `loss.compile=true` turns it on for any job.
compile: false
# each scale's loss differentiated down to its head's input, its head's parameters and the poses as
# soon as it is computed, and its graph freed then (depthbins/losses/staged.py): the same gradients to
# float round-off, one scale's loss graph alive at a time instead of four (continuous step at 416x128,
# B 8: peak RSS about 2.7 instead of 3.3 GB), and the discrete heads' volumes kept from forward to
# backward instead of recomputed (bench/README.md). false: one backward over the whole step.
staged_backward: true
# with staged_backward: keep every discrete volume until its scale's stage (nothing recomputed);
# false: a volume over volume.CACHE_BYTES (ADDV-128's scale 0 at 416x128, B 8: 218 MB) is recomputed
# for its occupancy and its backward instead: less peak memory, more arithmetic a step
keep_volumes: true
# with staged_backward: stage each scale's loss this many images at a time, the heads run by the
# objective on those images only (one image's volume and loss graph alive at a time); 0 = the whole
# batch in one stage per scale; auto = 1 from 2^17 pixels a batch (416x128, B 8: the step's peak of
# live tensors 961 MB for continuous, 975 for ADDV-128, against 1136 and 1408 per scale, at 1.01x the
# time), else 0 (64x192, B 4: per image saves little and costs 1.11x). The same gradients to float
# round-off (tests/test_staged.py).
stage_images: auto
