# Claims (a) and (b) of the Gaussian-GCNN ablation again, with GGT at the σ_q that the σ_q study
# (gaussian_sigma_seeds.yaml) chose on validation data: 1/3 of the opening, the best mean validation
# accuracy over seeds 0, 1, 2 (the ablation's GGT rows used 1/12, the default then; 1/3 is the
# default now). Every trial here is a complete trial of those two studies (same composed config
# and seed, `reuse`), so this study trains nothing (the rows without GGT spell the σ_q they ran with, 1/12, which
# they do not use: today's default would make their composed configs differ from the ablation's trials); it pairs the rows on the same 500 test images. Run it after both studies, next to their
# storages:
#   python -m zoo sweep sweeps/ggt_wide_sigma_seeds.yaml size=cpu
#   python -m zoo sweep report sweeps/ggt_wide_sigma_seeds.yaml size=cpu
study: ggt_wide_sigma_seeds
base: [callbacks=study, logger=csv, data.test_seed=0]
reuse: [gaussian_ablation_seeds, gaussian_sigma_seeds]
metric: val/acc
direction: maximize
test: true
sampler:
  type: repeat
  seeds: [0, 1, 2]
  configs:
    - {name: baseline, model: gaussian_gcnn, model.channels: 8, model.glff: false, model.ggt: false, model.dcn: false, model.targets.sigma_q: 0.08333333333333333}
    - {name: glff, model: gaussian_gcnn, model.channels: 8, model.glff: true, model.ggt: false, model.dcn: false, model.targets.sigma_q: 0.08333333333333333}
    - {name: ggt, model: gaussian_gcnn, model.channels: 8, model.glff: false, model.ggt: true, model.dcn: false, model.targets.sigma_q: 0.08333333333333333}
    - {name: ggt_sigma_1_3, model: gaussian_gcnn, model.channels: 8, model.glff: false, model.ggt: true, model.dcn: false, model.targets.sigma_q: 0.3333333333333333}
pruner: {type: none}
trials: 12
claims:
  - {name: "(a) GLFF gains more than GGT (σ_q 1/3) at IoU 0.25", a: glff, b: ggt_sigma_1_3, metric: iou_0.25}
  - {name: "(b) GGT (σ_q 1/3) helps at IoU 0.45", a: ggt_sigma_1_3, b: baseline, metric: iou_0.45}
  - {name: "(b) GGT (σ_q 1/3) helps at IoU 0.25", a: ggt_sigma_1_3, b: baseline, metric: iou_0.25}
  - {name: "(b) GGT (σ_q 1/3) drops less from IoU 0.25 to 0.45", a: ggt_sigma_1_3, b: baseline, metric: drop_0.25_0.45}
  - {name: "σ_q 1/3 > 1/12, IoU 0.25", a: ggt_sigma_1_3, b: ggt, metric: iou_0.25}
  - {name: "σ_q 1/3 > 1/12, IoU 0.45", a: ggt_sigma_1_3, b: ggt, metric: iou_0.45}
sizes:
  smoke: [trainer=debug, trainer.max_epochs=2, callbacks.plateau.min_epochs=1, callbacks.plateau.patience=2, data.n_train=8, data.n_val=4, data.n_test=4, data.batch_size=4, data.num_workers=0, data.image_size=64]
  cpu: [experiment=study_cpu]
