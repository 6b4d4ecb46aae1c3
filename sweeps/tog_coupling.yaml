# Coupled (TOG-v1) vs decoupled (TOG-v2) scoring on complete and partial views, repeated seeds
# (GCNGrasp-VP, Tong et al., 2026, against GCNGrasp, Murali et al., 2020).
study: tog_coupling
base: [model=tog_v2, data=synthetic_tog, callbacks=minimal, logger=csv]   # model: set per configuration below
metric: val/instance_map
direction: maximize
sampler:
  type: repeat
  configs:
    - {model: tog_v1, data.views: complete}
    - {model: tog_v2, data.views: complete}
    - {model: tog_v1, data.views: partial}
    - {model: tog_v2, data.views: partial}
  seeds: [0, 1, 2]
pruner: {type: none}
trials: 12
sizes:
  smoke: [trainer=debug, data.n_instances_per_class=2, data.num_points=256, data.grasps_per_sample=8, data.batch_size=4, model.width=4]
  full: [trainer=gpu, trainer.max_epochs=60, data.n_instances_per_class=24, data.batch_size=16, model.width=32]
