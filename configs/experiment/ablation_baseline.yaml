# @package _global_
# Gaussian-GCNN ablation, row "no GLFF, no GGT, no DCN": the data and schedule of ablation_full, other flags.
#   python -m zoo fit experiment=ablation_baseline
defaults:
  - ablation_full
  - _self_
name: ablation_baseline
model:
  glff: false
  ggt: false
  dcn: false
