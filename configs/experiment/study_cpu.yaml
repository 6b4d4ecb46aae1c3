# @package _global_
# The 2-core protocol of the planar seed studies (sweeps/gaussian_ablation_seeds.yaml,
# gaussian_sigma_seeds.yaml, angle_bins_seeds.yaml: `size=cpu`), one trial per core
# (OMP_NUM_THREADS=1, two sweep workers):
# - the hard synthetic preset (clutter, thin and curved objects, noisy depth), which does not
#   saturate: GG-CNN-target Gaussian-GCNN reached 0.69-0.79 at IoU 0.25 on validation after
#   10-14 epochs here at a constant learning rate;
# - 96-px images, 800 training / 500 validation scenes (scenes follow the trial's seed), 500 test
#   scenes drawn from test_seed 0 whatever the seed, so that every trial is tested on the same images;
# - batch 8, up to 15 epochs (1,500 Adam steps) with a cosine decay of the learning rate to 1% so
#   that a run ends on a plateau; validation every epoch on the moving average of the weights
#   (callbacks.ema, decay 0.998), after the batch-norm statistics are re-estimated for them over
#   the whole training split (callbacks.precise_bn); checkpoints and the test hold the averaged
#   weights; the plateau rule of callbacks=study (the last 3 validations within 1 point) may stop
#   a run after epoch 8.
#   Why: a first run with 200 validation scenes and PyTorch's running batch-norm statistics swung by
#   5 points between its last epochs (0.72, 0.665, 0.735): re-estimating the statistics of one
#   checkpoint alone moved it by 4 points. With them re-estimated and 500 validation scenes the
#   plain weights still moved 5 points between the last two epochs (0.688, 0.742) at a learning
#   rate of 2e-5; re-estimating the statistics from other training batches moved it by 0.0.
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
  max_epochs: 15
model:
  optim:
    scheduler: cosine
callbacks:
  plateau:
    min_epochs: 8
