# @package _global_
# The 2-core protocol of the planar seed studies (sweeps/gaussian_ablation_seeds.yaml,
# gaussian_sigma_seeds.yaml, angle_bins_seeds.yaml: `size=cpu`), one trial per core
# (OMP_NUM_THREADS=1, two sweep workers):
# - the hard synthetic preset (clutter, thin and curved objects, noisy depth), which does not
#   saturate: GG-CNN-target Gaussian-GCNN reached 0.69-0.79 at IoU 0.25 on validation after
#   10-14 epochs here at a constant learning rate;
# - 96-px images, 800 training / 500 validation scenes (scenes follow the trial's seed), 500 test
#   scenes drawn from test_seed 0 whatever the seed, so that every trial is tested on the same images;
# - batch 8, up to 40 epochs (4,000 Adam steps) with a cosine decay of the learning rate to 1%;
#   validation every epoch on the moving average of the weights (callbacks.ema, decay 0.99: about
#   the last 100 steps) after the batch-norm statistics are re-estimated for it over the whole
#   training split (callbacks.precise_bn); checkpoints and the test hold the averaged weights; the
#   plateau rule of callbacks=study (the last 3 validations within 1 point) may stop a run after
#   epoch 20. The Gaussian-GCNN rows of the studies run at C = 8 (sweeps/*_seeds.yaml).
# The fourth protocol, and the first to meet the rule: every ablation trial stopped on it after
# 20-27 epochs, 8-12 min each (studies/gaussian_ablation/README.md has the three before it and why
# each missed: 15 epochs at C = 16 left the baseline rising and swinging 5 points between its last
# validations; a 0.998 moving average lagged 10 points).
#   python -m zoo fit experiment=study_cpu model=gaussian_gcnn model.dcn=false
defaults:
  - override /data: synthetic_planar_hard
  - override /callbacks: study
  - _self_
data:
  image_size: 96
  n_train: 800
  n_val: 500
  n_test: 500
  test_seed: 0
  batch_size: 8
  num_workers: 0
trainer:
  max_epochs: 40
model:
  optim:
    scheduler: cosine
callbacks:
  plateau:
    min_epochs: 20
