# Weights & Biases, offline by default (sync later with `wandb sync`); logger.wandb.offline=false to stream.
defaults:
  - csv
wandb:
  _target_: lightning.pytorch.loggers.WandbLogger
  save_dir: ${run_dir}
  project: graspzoo
  name: ${name}
  offline: true
