# σ_q, the width of GGT's quality Gaussian across the centre line (a fraction of each rectangle's
# opening; the paper leaves it open; 1/12 was the default when this study ran, 1/3 since, chosen
# here on validation data), on the +GGT row of the ablation (Gaussian-GCNN, GGT only), each value
# over seeds 0, 1, 2, tested on the same images (see gaussian_ablation_seeds.yaml).
#   python -m zoo sweep sweeps/gaussian_sigma_seeds.yaml size=cpu --workers 2
#   python -m zoo sweep report sweeps/gaussian_sigma_seeds.yaml size=cpu
study: gaussian_sigma_seeds
base: [model=gaussian_gcnn, model.channels=8, model.glff=false, model.ggt=true, model.dcn=false, callbacks=study, logger=csv, data.test_seed=0]
# the 1/12 row (K = 18) is the ablation's +GGT row, same composed config and seeds: its trials are reused
reuse: [gaussian_ablation_seeds]
metric: val/acc
direction: maximize
test: true
sampler:
  type: repeat
  seeds: [0, 1, 2]
  configs:
    - {name: sigma_q_1_24, model.targets.sigma_q: 0.041666666666666664}
    - {name: sigma_q_1_12, model.targets.sigma_q: 0.08333333333333333}
    - {name: sigma_q_1_6, model.targets.sigma_q: 0.16666666666666666}
    - {name: sigma_q_1_3, model.targets.sigma_q: 0.3333333333333333}
pruner: {type: none}
trials: 12
claims:
  - {name: "1/12 vs 1/24, IoU 0.25", a: sigma_q_1_12, b: sigma_q_1_24, metric: iou_0.25}
  - {name: "1/12 vs 1/6, IoU 0.25", a: sigma_q_1_12, b: sigma_q_1_6, metric: iou_0.25}
  - {name: "1/12 vs 1/3, IoU 0.25", a: sigma_q_1_12, b: sigma_q_1_3, metric: iou_0.25}
  - {name: "1/12 vs 1/3, IoU 0.45", a: sigma_q_1_12, b: sigma_q_1_3, metric: iou_0.45}
sizes:
  smoke: [trainer=debug, trainer.max_epochs=2, callbacks.plateau.min_epochs=1, callbacks.plateau.patience=2, data.n_train=8, data.n_val=4, data.n_test=4, data.batch_size=4, data.num_workers=0, data.image_size=64]
  cpu: [experiment=study_cpu]
