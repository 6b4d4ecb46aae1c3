# lambda, the weight of TOG-v2's affordance loss (0 = no affordance supervision), over seeds 0, 1, 2
# (issue 19 item 3): the study behind the affordance-weight finding of GCNGrasp-VP (Tong et al.,
# 2026): "lambda should be small: a noisy centroid-based affordance signal must not dominate the
# grasp loss". Six rows, lambda in {0, 0.05, 0.1, 0.3, 1, 3}, TOG-v2 on complete views, held-out
# instances. Every trial stops on a plateau of val/instance_map (callbacks=study), then tests its best
# checkpoint (chosen on validation; test: true): test instance / class / task mAP and the affordance
# quality of zoo.metrics.affordance against the benchmark's task-part labels (test/affordance_ap:
# AP of the per-point affordance for the task part's points; test/affordance_peak_dist: metres from
# the affordance peak to the task part; test/affordance_peak_hit: share of peaks on the part; also
# logged at validation). lambda = 0 leaves the head untrained: its affordance figures are the chance
# level. data.test_seed=0: every trial is tested on the same samples (paired bootstrap over instances).
#
# size=cpu: the protocol of sweeps/tog_coupling.yaml (see the figures there; TOG-v2, complete views:
# about 6.5 min per trial on one core, extrapolated from a 12-epoch probe); 18 trials, 2 workers:
# about 1 h.
# Launch and report: studies/tog_lambda/README.md (not run yet).
study: tog_lambda
base: [model=tog_v2, model.graph=none, data=synthetic_tog, callbacks=study, logger=csv, data.test_seed=0]
metric: val/instance_map
direction: maximize
test: true
sampler:
  type: repeat
  seeds: [0, 1, 2]
  configs:
    - {name: lambda_0, model.affordance.weight: 0.0}
    - {name: lambda_0.05, model.affordance.weight: 0.05}
    - {name: lambda_0.1, model.affordance.weight: 0.1}
    - {name: lambda_0.3, model.affordance.weight: 0.3}
    - {name: lambda_1, model.affordance.weight: 1.0}
    - {name: lambda_3, model.affordance.weight: 3.0}
pruner: {type: none}
trials: 18
claims:
  # small lambda is best: lambda = 1 and lambda = 3 worse than each small lambda (read the best small
  # lambda off the validation column of the trials table, not off these test figures)
  - {name: "lambda 0.05 > lambda 1", a: lambda_0.05, b: lambda_1, metric: instance_map}
  - {name: "lambda 0.1 > lambda 1", a: lambda_0.1, b: lambda_1, metric: instance_map}
  - {name: "lambda 0.3 > lambda 1", a: lambda_0.3, b: lambda_1, metric: instance_map}
  - {name: "lambda 0.05 > lambda 3", a: lambda_0.05, b: lambda_3, metric: instance_map}
  - {name: "lambda 0.1 > lambda 3", a: lambda_0.1, b: lambda_3, metric: instance_map}
  - {name: "lambda 0.3 > lambda 3", a: lambda_0.3, b: lambda_3, metric: instance_map}
  # and the affordance supervision itself helps the grasp scores
  - {name: "lambda 0.1 > lambda 0", a: lambda_0.1, b: lambda_0, metric: instance_map}
sizes:
  smoke: [trainer=debug, trainer.max_epochs=2, callbacks.plateau.min_epochs=1, callbacks.plateau.patience=2, data.n_instances_per_class=2, data.num_points=256, data.grasps_per_sample=8, data.batch_size=4, model.width=4, 'model.npoints=[32,8]', model.knn=8]
  cpu: [trainer=cpu, trainer.max_epochs=24, callbacks.plateau.min_epochs=14, data.n_instances_per_class=24, data.val_fraction=0.2, data.num_points=512, data.batch_size=8, model.width=16]
  full: [trainer=gpu, trainer.max_epochs=60, callbacks.plateau.min_epochs=30, data.n_instances_per_class=24, data.val_fraction=0.2, data.batch_size=16, model.width=32]
