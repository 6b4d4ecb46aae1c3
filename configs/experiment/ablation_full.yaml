# @package _global_
# Gaussian-GCNN ablation, row "GLFF+GGT+DCN" (the full model). Every ablation_* row shares
# this file's data and schedule, and changes only the model:
#   python -m zoo fit experiment=ablation_full
#   python -m zoo test experiment=ablation_full ckpt=checkpoints/ablation_full/RUN/checkpoints/last.ckpt
# The test step reports rectangle accuracy at IoU 0.25-0.45 x angle 30/20/15 degrees
# (test/acc_iou25 ... test/acc_iou45_ang15), the "accuracy as thresholds tighten" table.
defaults:
  - override /model: gaussian_gcnn
  - override /data: synthetic_planar_hard
name: ablation_full
model:
  glff: true
  ggt: true
  dcn: true
data:
  image_size: 224
  batch_size: 8
  n_train: 4000
  n_val: 400
  n_test: 400
trainer:
  max_epochs: 30
