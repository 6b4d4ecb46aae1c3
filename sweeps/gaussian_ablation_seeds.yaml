# The Gaussian-GCNN ablation (issue 18) over seeds, tested on the same images: nine rows (the six
# Gaussian-GCNN variants, GR-ConvNet, GG-CNN, and GGT as first read), each over seeds 0, 1, 2. Every trial stops on a
# plateau of val/acc (callbacks=study), then tests its best checkpoint (chosen on validation;
# test: true) and writes test_items.csv, per-image correctness for the paired tests of `claims`.
# The test scenes come from data.test_seed=0 whatever the trial's seed (train/val follow the seed).
#   python -m zoo sweep sweeps/gaussian_ablation_seeds.yaml size=smoke
#   python -m zoo sweep report sweeps/gaussian_ablation_seeds.yaml size=smoke
study: gaussian_ablation_seeds
base: [callbacks=study, logger=csv, data.test_seed=0]
metric: val/acc
direction: maximize
test: true
sampler:
  type: repeat
  seeds: [0, 1, 2]
  # the GGT rows at σ_q = 1/12 of the opening, the default when this study ran (its records are at
  # 1/12; the σ_q study then chose 1/3 on validation data, see ggt_wide_sigma_seeds.yaml)
  configs:
    - {name: baseline, model: gaussian_gcnn, model.channels: 8, model.glff: false, model.ggt: false, model.dcn: false}
    - {name: glff, model: gaussian_gcnn, model.channels: 8, model.glff: true, model.ggt: false, model.dcn: false}
    - {name: ggt, model: gaussian_gcnn, model.channels: 8, model.glff: false, model.ggt: true, model.dcn: false, model.targets.sigma_q: 0.08333333333333333}
    - {name: dcn, model: gaussian_gcnn, model.channels: 8, model.glff: false, model.ggt: false, model.dcn: true}
    - {name: glff_ggt, model: gaussian_gcnn, model.channels: 8, model.glff: true, model.ggt: true, model.dcn: false, model.targets.sigma_q: 0.08333333333333333}
    - {name: full, model: gaussian_gcnn, model.channels: 8, model.glff: true, model.ggt: true, model.dcn: true, model.targets.sigma_q: 0.08333333333333333}
    # GR-ConvNet at half its paper width (C = 16): at C = 32 a training step costs 94 GFLOP at 96 px,
    # six times the full Gaussian-GCNN's 15 (benchmarks/planar_train.py), too much for the 2-core protocol
    - {name: grconvnet, model: grconvnet, model.channels: 16}
    - {name: ggcnn, model: ggcnn}
    # GGT as first read (Smooth-L1 regression of the K bins over every pixel, the best rectangle's
    # label where bands overlap), the reading whose lag the cross-entropy default fixes
    - {name: ggt_smoothl1, model: gaussian_gcnn, model.channels: 8, model.glff: false, model.ggt: true, model.dcn: false, model.targets.sigma_q: 0.08333333333333333, model.loss.angle_loss: smooth_l1, model.loss.angle_pixels: all, model.targets.angle_overlap: best}
pruner: {type: none}
trials: 27
claims:
  # (a) GLFF alone gives the larger gain at the standard threshold
  - {name: "(a) GLFF helps at IoU 0.25", a: glff, b: baseline, metric: iou_0.25}
  - {name: "(a) GLFF gains more than GGT at IoU 0.25", a: glff, b: ggt, metric: iou_0.25}
  # (b) GGT alone degrades more slowly as IoU tightens
  - {name: "(b) GGT helps at IoU 0.45", a: ggt, b: baseline, metric: iou_0.45}
  - {name: "(b) GGT helps at IoU 0.25", a: ggt, b: baseline, metric: iou_0.25}
  # ... and directly: the share of images right at IoU 0.25 but wrong at 0.45 is smaller with GGT
  - {name: "(b) GGT drops less from IoU 0.25 to 0.45", a: ggt, b: baseline, metric: drop_0.25_0.45}
  - {name: "(b) GLFF+GGT drops less than GLFF", a: glff_ggt, b: glff, metric: drop_0.25_0.45}
  # the fix of GGT's lag (chosen on validation data) on the test split
  - {name: "GGT cross-entropy > GGT Smooth-L1, IoU 0.25", a: ggt, b: ggt_smoothl1, metric: iou_0.25}
  - {name: "GGT cross-entropy > GGT Smooth-L1, IoU 0.45", a: ggt, b: ggt_smoothl1, metric: iou_0.45}
  # (c) GLFF+GGT+DCN is best at every threshold
  - {name: "(c) full > baseline, IoU 0.25", a: full, b: baseline, metric: iou_0.25}
  - {name: "(c) full > baseline, IoU 0.45", a: full, b: baseline, metric: iou_0.45}
  - {name: "(c) full > glff, IoU 0.25", a: full, b: glff, metric: iou_0.25}
  - {name: "(c) full > glff, IoU 0.45", a: full, b: glff, metric: iou_0.45}
  - {name: "(c) full > ggt, IoU 0.25", a: full, b: ggt, metric: iou_0.25}
  - {name: "(c) full > ggt, IoU 0.45", a: full, b: ggt, metric: iou_0.45}
  - {name: "(c) full > dcn, IoU 0.25", a: full, b: dcn, metric: iou_0.25}
  - {name: "(c) full > dcn, IoU 0.45", a: full, b: dcn, metric: iou_0.45}
  - {name: "(c) full > glff_ggt, IoU 0.25", a: full, b: glff_ggt, metric: iou_0.25}
  - {name: "(c) full > glff_ggt, IoU 0.45", a: full, b: glff_ggt, metric: iou_0.45}
  - {name: "(c) full > grconvnet, IoU 0.25", a: full, b: grconvnet, metric: iou_0.25}
  - {name: "(c) full > grconvnet, IoU 0.45", a: full, b: grconvnet, metric: iou_0.45}
  - {name: "(c) full > ggcnn, IoU 0.25", a: full, b: ggcnn, metric: iou_0.25}
  - {name: "(c) full > ggcnn, IoU 0.45", a: full, b: ggcnn, metric: iou_0.45}
sizes:
  smoke: [trainer=debug, trainer.max_epochs=2, callbacks.plateau.min_epochs=1, callbacks.plateau.patience=2, data.n_train=8, data.n_val=4, data.n_test=4, data.batch_size=4, data.num_workers=0, data.image_size=64]
  # the 2-core protocol (configs/experiment/study_cpu.yaml: hard preset, 96 px, 800/500 scenes,
  # 500 test scenes of test_seed 0, up to 40 epochs with a cosine schedule, validation on a moving
  # average of the weights with re-estimated batch-norm statistics, plateau rule after epoch 20);
  # run with OMP_NUM_THREADS=1 and --workers 2
  cpu: [experiment=study_cpu]
