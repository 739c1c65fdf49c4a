# Weights & Biases, offline unless you choose otherwise (logger.wandb.mode=online, or WANDB_MODE=online):
# offline runs never touch the network; `wandb sync <run dir>/wandb/offline-run-*` uploads them later.
wandb:
  _target_: lightning.pytorch.loggers.WandbLogger
  project: depthbins
  name: null
  save_dir: ${paths.output_dir}
  mode: ${oc.env:WANDB_MODE,offline}
  tags: ${tags}
  log_model: false
