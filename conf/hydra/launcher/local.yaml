# submitit's local executor: the cluster's path (time limit, SIGUSR2 warning, requeue into the same
# run) with processes on this machine — for trying a sweep before submitting it.
#   depthbins-train -m hydra/launcher=local hydra.launcher.timeout_min=30 seed=0,1
_target_: hydra_plugins.depthbins_launcher.LocalLauncher   # Hydra's, waiting for every job (app/launchers.py); options without its schema
submitit_folder: ${hydra.sweep.dir}/.submitit/%j
timeout_min: 60               # minutes per attempt (whole minutes)
signal_delay_s: 30            # SIGUSR2 this long before the limit: the job saves and requeues itself
max_num_timeout: 10
nodes: 1
tasks_per_node: 1
gpus_per_node: null
cpus_per_task: null
mem_gb: null
name: ${hydra.job.name}
stderr_to_stdout: false
