# @package _global_
# Gaussian-GCNN ablation, row "+GGT": the data and schedule of ablation_full, other flags.
#   python -m zoo fit experiment=ablation_ggt
defaults:
  - ablation_full
  - _self_
name: ablation_ggt
model:
  glff: false
  ggt: true
  dcn: false
