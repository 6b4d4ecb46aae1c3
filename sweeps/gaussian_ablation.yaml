# Ablation table of the Gaussian-GCNN: every combination of DCN, GLFF and Gaussian-guided targets.
study: gaussian_ablation
base: [model=gaussian_gcnn, callbacks=minimal, logger=csv]
space:
  model.dcn: {type: categorical, choices: [false, true]}
  model.glff: {type: categorical, choices: [false, true]}
  model.ggt: {type: categorical, choices: [false, true]}
metric: val/acc
direction: maximize
sampler: {type: grid, seed: 0}
pruner: {type: none}
trials: 8
sizes:
  smoke: [trainer=debug, data.n_train=8, data.n_val=4, data.n_test=2, data.batch_size=4, data.num_workers=0, data.image_size=64, model.channels=4]
  # 2 CPU cores (OMP_NUM_THREADS=1), about 5 min per trial: the hard preset at 96 px, 400 scenes, 3 epochs
  cpu: [data=synthetic_planar_hard, data.image_size=96, data.n_train=400, data.n_val=100, data.n_test=200, data.batch_size=8, data.num_workers=0, trainer.max_epochs=3]
  full: [trainer=gpu, trainer.max_epochs=30, data.n_train=2000, data.n_val=200, data.batch_size=16]
