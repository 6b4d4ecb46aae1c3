# @package _global_
# `make demo`: GG-CNN on synthetic scenes, sized for 2 CPU cores in a few minutes.
name: demo
data:
  n_train: 1200
  n_val: 200
  batch_size: 8
trainer:
  max_epochs: 4
