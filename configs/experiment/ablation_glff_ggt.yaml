# @package _global_
# Gaussian-GCNN ablation, row "GLFF+GGT": the data and schedule of ablation_full, other flags.
#   python -m zoo fit experiment=ablation_glff_ggt
defaults:
  - ablation_full
  - _self_
name: ablation_glff_ggt
model:
  glff: true
  ggt: true
  dcn: false
