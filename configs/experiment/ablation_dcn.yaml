# @package _global_
# Gaussian-GCNN ablation, row "+DCN": the data and schedule of ablation_full, other flags.
#   python -m zoo fit experiment=ablation_dcn
defaults:
  - ablation_full
  - _self_
name: ablation_dcn
model:
  glff: false
  ggt: false
  dcn: true
