# DDP over SLURM's nodes x tasks (one task per GPU), with hydra/launcher=slurm:
#   depthbins-train -m hydra/launcher=slurm trainer=multinode hydra.launcher.nodes=2 hydra.launcher.tasks_per_node=4 hydra.launcher.gpus_per_node=4
defaults:
  - ddp
num_nodes: ${oc.decode:${oc.env:SLURM_NNODES}}
devices: ${oc.decode:${oc.env:SLURM_NTASKS_PER_NODE}}
