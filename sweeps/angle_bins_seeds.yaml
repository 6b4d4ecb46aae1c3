# K, the number of GGT's angle bins over [-90°, 90°) (default 18), on the +GGT row of the ablation
# (Gaussian-GCNN, GGT only), each value over seeds 0, 1, 2, tested on the same images, at IoU
# 0.25-0.45 and at the 15° angle threshold, where coarse bins should cost most.
#   python -m zoo sweep sweeps/angle_bins_seeds.yaml size=cpu --workers 2
#   python -m zoo sweep report sweeps/angle_bins_seeds.yaml size=cpu
study: angle_bins_seeds
# at σ_q = 1/12, the default when the study ran (1/3 was chosen on validation data after it)
base: [model=gaussian_gcnn, model.channels=8, model.glff=false, model.ggt=true, model.dcn=false, model.targets.sigma_q=0.08333333333333333, callbacks=study, logger=csv, data.test_seed=0]
# the K = 18 row (σ = 1/12) is the ablation's +GGT row, same composed config and seeds: its trials are reused
reuse: [gaussian_ablation_seeds]
metric: val/acc
direction: maximize
test: true
sampler:
  type: repeat
  seeds: [0, 1, 2]
  configs:
    - {name: k6, model.angle_bins: 6}
    - {name: k12, model.angle_bins: 12}
    - {name: k18, model.angle_bins: 18}
    - {name: k36, model.angle_bins: 36}
pruner: {type: none}
trials: 12
claims:
  - {name: "K=18 vs K=6, IoU 0.25", a: k18, b: k6, metric: iou_0.25}
  - {name: "K=18 vs K=6, angle 15°", a: k18, b: k6, metric: angle_15}
  - {name: "K=18 vs K=12, IoU 0.25", a: k18, b: k12, metric: iou_0.25}
  - {name: "K=18 vs K=36, IoU 0.25", a: k18, b: k36, metric: iou_0.25}
sizes:
  smoke: [trainer=debug, trainer.max_epochs=2, callbacks.plateau.min_epochs=1, callbacks.plateau.patience=2, data.n_train=8, data.n_val=4, data.n_test=4, data.batch_size=4, data.num_workers=0, data.image_size=64]
  cpu: [experiment=study_cpu]
