# K, the number of angle bins over [-90°, 90°) of the Gaussian-GCNN (grid over the choices).
study: angle_bins
base: [model=gaussian_gcnn, callbacks=minimal, logger=csv]
space:
  model.angle_bins: {type: categorical, choices: [6, 9, 12, 18, 24, 36]}
metric: val/acc
direction: maximize
sampler: {type: grid, seed: 0}
pruner: {type: none}
trials: 6
sizes:
  smoke: [trainer=debug, data.n_train=8, data.n_val=4, data.n_test=2, data.batch_size=4, data.num_workers=0, data.image_size=64, model.channels=4]
  full: [trainer=gpu, trainer.max_epochs=30, data.n_train=2000, data.n_val=200, data.batch_size=16]
