# Coupled (TOG-v1) vs decoupled (TOG-v2) scoring, with and without the affordance loss, on complete
# and partial views, on held-out instances and held-out tasks, over seeds 0, 1, 2 (issue 19 item 2;
# GCNGrasp-VP, Tong et al., 2026, against GCNGrasp, Murali et al., 2020). Twelve rows:
#   v1          TOG-v1 (coupled: the cloud is encoded once per grasp)
#   v2_lambda0  TOG-v2 without the affordance loss (model.affordance.weight=0)
#   v2_aff      TOG-v2 with it (the default lambda, 0.5)
# each on data.views=complete|partial and data.split=instance|task. Every trial stops on a plateau of
# val/instance_map (callbacks=study) and then tests its best checkpoint (chosen on validation;
# test: true), writing per-grasp test_items.csv for the claims' paired bootstrap over test instances.
# data.test_seed=0: every trial, whatever its seed, sees the same benchmark objects and the same test
# fold (the seed draws the validation groups, the training order and the initialisation), so rows on
# complete and partial views of one split are tested on the same instances.
#
# size=cpu, the converging CPU protocol (probes on the shared 2-core machine, OMP_NUM_THREADS=1, under
# a load average of 5-8; commands in studies/tog_coupling/README.md):
#   data: 24 instances per class (216 objects), val_fraction 0.2 (32 validation instances on the
#   instance split), 512 points, 1 partial view per instance (so complete and partial rows train on
#   the same number of samples), batch 8; model width 16 (the default); cosine schedule over 24
#   epochs; plateau rule: last 3 validations of val/instance_map within 0.01, from epoch 14 on.
#   Measured: TOG-v2, complete views, instance split, a 12-epoch cosine: 14.5 s per epoch, 208 s
#   for the whole trial (27 s generation, test included); val instance mAP over the last three
#   validations 0.847 / 0.849 / 0.848 (span 0.002: converged by the rule at epoch 12), test instance
#   / class / task mAP 0.880 / 0.855 / 0.855. TOG-v1, partial views: 31 and 44 s for its first two
#   epochs (25 s generation with rendering). With 24 epochs that is about 6.5 min per TOG-v2 trial
#   and 13-18 min per TOG-v1 trial on one core (extrapolated, not measured: the last three epochs
#   of a 24-epoch cosine run at a smaller learning rate than those of the 12-epoch probe; TOG-v1's
#   convergence was not probed). 36 trials, 2 workers: about 2.5-3.5 h.
#   The convergence column and the learning curves of the report say whether every row did converge.
#   Launch and report: studies/tog_coupling/README.md (not run yet).
# model.graph pins the task-class graph each model had when the study was designed (TOG-v1: learnt from
# the training pairs; TOG-v2: none); the semantic-graph rows are sweeps/tog_graph.yaml.
study: tog_coupling
base: [model=tog_v2, data=synthetic_tog, callbacks=study, logger=csv, data.test_seed=0]   # model: set per configuration below
metric: val/instance_map
direction: maximize
test: true
sampler:
  type: repeat
  seeds: [0, 1, 2]
  configs:
    - {name: v1-complete-instance, model: tog_v1, model.graph: learnt, data.views: complete, data.split: instance}
    - {name: v2_lambda0-complete-instance, model: tog_v2, model.graph: none, model.affordance.weight: 0.0, data.views: complete, data.split: instance}
    - {name: v2_aff-complete-instance, model: tog_v2, model.graph: none, data.views: complete, data.split: instance}
    - {name: v1-partial-instance, model: tog_v1, model.graph: learnt, data.views: partial, data.split: instance}
    - {name: v2_lambda0-partial-instance, model: tog_v2, model.graph: none, model.affordance.weight: 0.0, data.views: partial, data.split: instance}
    - {name: v2_aff-partial-instance, model: tog_v2, model.graph: none, data.views: partial, data.split: instance}
    - {name: v1-complete-task, model: tog_v1, model.graph: learnt, data.views: complete, data.split: task}
    - {name: v2_lambda0-complete-task, model: tog_v2, model.graph: none, model.affordance.weight: 0.0, data.views: complete, data.split: task}
    - {name: v2_aff-complete-task, model: tog_v2, model.graph: none, data.views: complete, data.split: task}
    - {name: v1-partial-task, model: tog_v1, model.graph: learnt, data.views: partial, data.split: task}
    - {name: v2_lambda0-partial-task, model: tog_v2, model.graph: none, model.affordance.weight: 0.0, data.views: partial, data.split: task}
    - {name: v2_aff-partial-task, model: tog_v2, model.graph: none, data.views: partial, data.split: task}
pruner: {type: none}
trials: 36
claims:
  # (1) v2 with the affordance loss >= v1 on instance and on task generalisation: at most 0.02 mAP
  #     worse (non-inferiority), and the strict version (a > b, bootstrap p < 0.05)
  - {name: "(1) v2_aff >= v1, instance split, complete", a: v2_aff-complete-instance, b: v1-complete-instance, metric: instance_map, margin: 0.02}
  - {name: "(1) v2_aff >= v1, instance split, partial", a: v2_aff-partial-instance, b: v1-partial-instance, metric: instance_map, margin: 0.02}
  - {name: "(1) v2_aff >= v1, task split, complete", a: v2_aff-complete-task, b: v1-complete-task, metric: task_map, margin: 0.02}
  - {name: "(1) v2_aff >= v1, task split, partial", a: v2_aff-partial-task, b: v1-partial-task, metric: task_map, margin: 0.02}
  - {name: "(1) v2_aff > v1, instance split, complete", a: v2_aff-complete-instance, b: v1-complete-instance, metric: instance_map}
  - {name: "(1) v2_aff > v1, instance split, partial", a: v2_aff-partial-instance, b: v1-partial-instance, metric: instance_map}
  - {name: "(1) v2_aff > v1, task split, complete", a: v2_aff-complete-task, b: v1-complete-task, metric: task_map}
  - {name: "(1) v2_aff > v1, task split, partial", a: v2_aff-partial-task, b: v1-partial-task, metric: task_map}
  - {name: "(1) the affordance loss helps, instance split", a: v2_aff-complete-instance, b: v2_lambda0-complete-instance, metric: instance_map}
  - {name: "(1) the affordance loss helps, task split", a: v2_aff-complete-task, b: v2_lambda0-complete-task, metric: task_map}
  # (2) partial views only marginally worse than complete shapes: at most 0.05 mAP worse
  - {name: "(2) v1: partial only marginally worse, instance split", a: v1-partial-instance, b: v1-complete-instance, metric: instance_map, margin: 0.05}
  - {name: "(2) v2_lambda0: partial only marginally worse, instance split", a: v2_lambda0-partial-instance, b: v2_lambda0-complete-instance, metric: instance_map, margin: 0.05}
  - {name: "(2) v2_aff: partial only marginally worse, instance split", a: v2_aff-partial-instance, b: v2_aff-complete-instance, metric: instance_map, margin: 0.05}
  - {name: "(2) v1: partial only marginally worse, task split", a: v1-partial-task, b: v1-complete-task, metric: task_map, margin: 0.05}
  - {name: "(2) v2_lambda0: partial only marginally worse, task split", a: v2_lambda0-partial-task, b: v2_lambda0-complete-task, metric: task_map, margin: 0.05}
  - {name: "(2) v2_aff: partial only marginally worse, task split", a: v2_aff-partial-task, b: v2_aff-complete-task, metric: task_map, margin: 0.05}
sizes:
  smoke: [trainer=debug, trainer.max_epochs=2, callbacks.plateau.min_epochs=1, callbacks.plateau.patience=2, data.n_instances_per_class=2, data.num_points=256, data.grasps_per_sample=8, data.batch_size=4, data.n_views=1, model.width=4]
  cpu: [trainer=cpu, trainer.max_epochs=24, callbacks.plateau.min_epochs=14, data.n_instances_per_class=24, data.val_fraction=0.2, data.num_points=512, data.n_views=1, data.batch_size=8, model.width=16]
  full: [trainer=gpu, trainer.max_epochs=60, callbacks.plateau.min_epochs=30, data.n_instances_per_class=24, data.val_fraction=0.2, data.n_views=1, data.batch_size=16, model.width=32]
