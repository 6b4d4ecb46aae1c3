# @package _global_
# `make demo`: GG-CNN on synthetic scenes, sized for 2 CPU cores in a few minutes
# (192-pixel crops; data generated in the training process, no worker processes).
name: demo
data:
  image_size: 192
  n_train: 1200
  n_val: 200
  batch_size: 8
  num_workers: 0
trainer:
  max_epochs: 3
