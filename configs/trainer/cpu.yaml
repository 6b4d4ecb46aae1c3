_target_: lightning.pytorch.Trainer
accelerator: cpu
devices: 1
max_epochs: 20
log_every_n_steps: 10
deterministic: false
num_sanity_val_steps: 0
