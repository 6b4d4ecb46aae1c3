# lambda, the weight of TOG-v2's affordance loss (0 = no affordance supervision), over repeated
# seeds: the study behind the affordance-weight figure of GCNGrasp-VP (Tong et al., 2026).
study: tog_lambda
base: [model=tog_v2, data=synthetic_tog, callbacks=minimal, logger=csv]
metric: val/instance_map
direction: maximize
sampler:
  type: repeat
  configs:
    - {model.affordance.weight: 0.0}
    - {model.affordance.weight: 0.1}
    - {model.affordance.weight: 0.5}
    - {model.affordance.weight: 1.0}
    - {model.affordance.weight: 2.0}
  seeds: [0, 1, 2]
pruner: {type: none}
trials: 15
sizes:
  smoke: [trainer=debug, data.n_instances_per_class=2, data.num_points=256, data.grasps_per_sample=8, data.batch_size=4, model.width=4, 'model.npoints=[32,8]', model.knn=8]
  full: [trainer=gpu, trainer.max_epochs=60, data.n_instances_per_class=24, data.batch_size=16, model.width=32]
