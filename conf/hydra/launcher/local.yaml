# submitit's local executor: the cluster's path (time limit, SIGUSR2 warning, requeue into the same
# run) with processes on this machine — for trying a sweep before submitting it.
#   depthbins-train -m hydra/launcher=local hydra.launcher.timeout_min=30 seed=0,1
_target_: hydra_plugins.hydra_submitit_launcher.submitit_launcher.LocalLauncher   # Hydra's own; options without its schema (app/launchers.py)
submitit_folder: ${hydra.sweep.dir}/.submitit/%j
timeout_min: 60               # minutes per attempt; submitit's local executor sends SIGUSR2 30 s before the limit
max_num_timeout: 10
nodes: 1
tasks_per_node: 1
gpus_per_node: null
cpus_per_task: null
mem_gb: null
name: ${hydra.job.name}
stderr_to_stdout: false
