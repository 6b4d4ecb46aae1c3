# @package _global_
# Gaussian-GCNN ablation, the GR-ConvNet baseline row: the data and schedule of ablation_full.
#   python -m zoo fit experiment=ablation_grconvnet
defaults:
  - override /model: grconvnet
  - override /data: synthetic_planar_hard
name: ablation_grconvnet
data:
  image_size: 224
  batch_size: 8
  n_train: 4000
  n_val: 400
  n_test: 400
trainer:
  max_epochs: 30
