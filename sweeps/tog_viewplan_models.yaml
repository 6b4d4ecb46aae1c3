# The TOG-v2 models of the view-planning study (issue 19 item 5: >= 3 seeds of the TOG model):
# TOG-v2 with the affordance loss at the default lambda, partial views, held-out instances, seeds
# 0, 1, 2 -- the `v2_aff-partial-instance` row of sweeps/tog_coupling.yaml at the same sizes, run
# on its own so that view planning need not wait for the whole coupling study. Every trial stops on
# a plateau of val/instance_map (callbacks=study) and tests its best checkpoint (chosen on
# validation). Then studies/tog_viewplan/seeds.sh plans with the three checkpoints:
#   python -m zoo sweep sweeps/tog_viewplan_models.yaml size=cpu --workers 2 --study tog_viewplan_models_cpu
#   bash studies/tog_viewplan/seeds.sh sweeps/runs/tog_viewplan_models_cpu checkpoints/tog_viewplan_seeds
study: tog_viewplan_models
base: [model=tog_v2, model.graph=none, data=synthetic_tog, callbacks=study, logger=csv, data.test_seed=0]
metric: val/instance_map
direction: maximize
test: true
sampler:
  type: repeat
  seeds: [0, 1, 2]
  configs:
    - {name: v2_aff-partial-instance, data.views: partial, data.split: instance}
pruner: {type: none}
trials: 3
sizes:
  smoke: [trainer=debug, trainer.max_epochs=2, callbacks.plateau.min_epochs=1, callbacks.plateau.patience=2, data.n_instances_per_class=2, data.num_points=256, data.grasps_per_sample=8, data.batch_size=4, data.n_views=1, model.width=4]
  cpu: [trainer=cpu, trainer.max_epochs=24, callbacks.plateau.min_epochs=14, data.n_instances_per_class=24, data.val_fraction=0.2, data.num_points=512, data.n_views=1, data.batch_size=8, model.width=16]
  full: [trainer=gpu, trainer.max_epochs=60, callbacks.plateau.min_epochs=30, data.n_instances_per_class=24, data.val_fraction=0.2, data.n_views=1, data.batch_size=16, model.width=32]
