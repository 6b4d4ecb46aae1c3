# @package _global_
# Gaussian-GCNN ablation, row "+GLFF": the data and schedule of ablation_full, other flags.
#   python -m zoo fit experiment=ablation_glff
defaults:
  - ablation_full
  - _self_
name: ablation_glff
model:
  glff: true
  ggt: false
  dcn: false
