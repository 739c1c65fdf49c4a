# Sweeps on a SLURM cluster through submitit (src/depthbins/app/launchers.py): one array job per
# sweep, each row requeued into its own run at the time limit until it finishes.
#   depthbins-train -m hydra/launcher=slurm experiment=t1_addv32,t1_ud32,... seed=0,1,2 hydra.launcher.partition=gpu
_target_: hydra_plugins.depthbins_launcher.SlurmLauncher   # Hydra's, waiting for every job (app/launchers.py); options without its schema
submitit_folder: ${hydra.sweep.dir}/.submitit/%j
timeout_min: 240              # the partition's time limit for one attempt (minutes)
signal_delay_s: 300           # SIGUSR2 this long before the limit: the job saves and requeues itself
max_num_timeout: 30           # requeues at the time limit (a 20-epoch row at 4 h per attempt needs a few)
array_parallelism: 64         # rows running at once
nodes: 1
tasks_per_node: 1             # one task per GPU (trainer=multinode: the trainer's devices)
gpus_per_node: 1
cpus_per_task: 8
mem_gb: 64
name: ${hydra.job.name}
stderr_to_stdout: false
partition: null
qos: null
comment: null
constraint: null
exclude: null
gres: null
cpus_per_gpu: null
gpus_per_task: null
mem_per_gpu: null
mem_per_cpu: null
account: null
additional_parameters: {}     # e.g. {requeue: true} so that SLURM requeues after a node failure too
setup: []                     # shell lines before the job, e.g. ["source ~/venvs/depthbins/bin/activate"]
