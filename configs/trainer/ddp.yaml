# Lightning DDP: one process per device. Multi-GPU on one node: trainer.devices=4.
# Multi-node: trainer.num_nodes=N and launch with torchrun or SLURM (srun); Lightning reads the
# environment those set. On CPU (tests): trainer.accelerator=cpu trainer.devices=2 (gloo).
defaults:
  - cpu
accelerator: auto
devices: auto
num_nodes: 1
strategy: ddp
sync_batchnorm: true
use_distributed_sampler: true
