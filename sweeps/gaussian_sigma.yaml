# σ_q (quality Gaussian across the centre line) and σ_a (angle-bin label) of the Gaussian-GCNN.
study: gaussian_sigma
base: [model=gaussian_gcnn, callbacks=minimal, logger=csv]
space:
  model.targets.sigma_q: {type: float, low: 0.03, high: 0.3, log: true}
  model.targets.sigma_a: {type: float, low: 0.25, high: 3.0, log: true}
metric: val/acc
direction: maximize
sampler: {type: tpe, seed: 0}
pruner: {type: median, n_warmup_steps: 2}
trials: 30
sizes:
  # smoke: 96 steps, enough to find grasps (trials 0 and 1: val/acc 0.25 of 16 images, ~45 s of CPU each; trainer=debug's 2 steps found none: 0.0)
  smoke: [trainer=cpu, trainer.max_epochs=8, data.n_train=96, data.n_val=16, data.n_test=2, data.batch_size=8, data.num_workers=0, data.image_size=64, model.channels=8]
  full: [trainer=gpu, trainer.max_epochs=30, data.n_train=2000, data.n_val=200, data.batch_size=16]
