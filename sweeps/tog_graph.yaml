# Held-out tasks through the semantic graph: the coupling study's task-split rows (sweeps/tog_coupling.yaml,
# studies/tog_coupling) rerun with the dataset's semantic graph (model.graph=data: GCNGrasp's knowledge-graph
# step, Murali et al., 2020), against the same models without it and against the shuffled-graph control,
# on complete and partial views, seeds 0, 1, 2. Twelve rows, each on data.views=complete|partial:
#   v1-graph        TOG-v1 over the synthetic benchmark's semantic graph (as GCNGrasp)
#   v1-learnt       TOG-v1 over the task-class graph learnt from the training pairs (the coupling study's v1 row:
#                   task mAP 0.477 complete / 0.487 partial there; a held-out task has no edge in that graph)
#   v1-shuffled     TOG-v1 over the shuffled graph (data.graph=shuffled: same nodes and number of edges per
#                   relation, edges redrawn at random, seeded by the trial's seed)
#   v2_aff-graph    TOG-v2 + affordance over the semantic graph
#   v2_aff-none     TOG-v2 + affordance without a graph (the coupling study's v2_aff row: 0.467 / 0.484)
#   v2_aff-shuffled TOG-v2 + affordance over the shuffled graph
# The synthetic graph (datamodules/tog/synthetic.py, synthetic_graph): task --needs--> part kind, class
# --has_part--> part kind, class --is_a--> super-class; the held-out tasks keep their edges, only their grasp
# labels are withheld (TaskGrasp's protocol). data.test_seed=0 as in the coupling study: the same benchmark
# objects and the same test fold (data.split=task, fold 0) for every trial, so the rows are tested on the
# same instances and the claims are paired over them. Protocol sizes as sweeps/tog_coupling.yaml
# (size=cpu: 24 instances per class, val_fraction 0.2, 512 points, 1 partial view, 24-epoch cosine, plateau
# rule from epoch 14): about 1.5 h of TOG-v1 and 0.7 h of TOG-v2 trials per view on 2 workers,
# extrapolated from the coupling study's 67 min for 36 trials (not run yet).
study: tog_graph
base: [model=tog_v2, data=synthetic_tog, callbacks=study, logger=csv, data.test_seed=0, data.split=task]
metric: val/instance_map
direction: maximize
test: true
sampler:
  type: repeat
  seeds: [0, 1, 2]
  configs:
    - {name: v1-graph-complete, model: tog_v1, model.graph: data, data.graph: data, data.views: complete}
    - {name: v1-learnt-complete, model: tog_v1, model.graph: learnt, data.views: complete}
    - {name: v1-shuffled-complete, model: tog_v1, model.graph: data, data.graph: shuffled, data.views: complete}
    - {name: v2_aff-graph-complete, model: tog_v2, model.graph: data, data.graph: data, data.views: complete}
    - {name: v2_aff-none-complete, model: tog_v2, model.graph: none, data.views: complete}
    - {name: v2_aff-shuffled-complete, model: tog_v2, model.graph: data, data.graph: shuffled, data.views: complete}
    - {name: v1-graph-partial, model: tog_v1, model.graph: data, data.graph: data, data.views: partial}
    - {name: v1-learnt-partial, model: tog_v1, model.graph: learnt, data.views: partial}
    - {name: v1-shuffled-partial, model: tog_v1, model.graph: data, data.graph: shuffled, data.views: partial}
    - {name: v2_aff-graph-partial, model: tog_v2, model.graph: data, data.graph: data, data.views: partial}
    - {name: v2_aff-none-partial, model: tog_v2, model.graph: none, data.views: partial}
    - {name: v2_aff-shuffled-partial, model: tog_v2, model.graph: data, data.graph: shuffled, data.views: partial}
pruner: {type: none}
trials: 36
claims:
  # (1) the graph's content helps held-out tasks: graph > its shuffled control (a > b, bootstrap p < 0.05)
  - {name: "(1) v1: graph > shuffled graph, complete", a: v1-graph-complete, b: v1-shuffled-complete, metric: task_map}
  - {name: "(1) v1: graph > shuffled graph, partial", a: v1-graph-partial, b: v1-shuffled-partial, metric: task_map}
  - {name: "(1) v2_aff: graph > shuffled graph, complete", a: v2_aff-graph-complete, b: v2_aff-shuffled-complete, metric: task_map}
  - {name: "(1) v2_aff: graph > shuffled graph, partial", a: v2_aff-graph-partial, b: v2_aff-shuffled-partial, metric: task_map}
  # (2) the graph lifts held-out tasks above today's ~0.48 task mAP: graph > the coupling study's rows
  - {name: "(2) v1: graph > learnt task-class graph (0.48), complete", a: v1-graph-complete, b: v1-learnt-complete, metric: task_map}
  - {name: "(2) v1: graph > learnt task-class graph (0.48), partial", a: v1-graph-partial, b: v1-learnt-partial, metric: task_map}
  - {name: "(2) v2_aff: graph > no graph (0.47), complete", a: v2_aff-graph-complete, b: v2_aff-none-complete, metric: task_map}
  - {name: "(2) v2_aff: graph > no graph (0.48), partial", a: v2_aff-graph-partial, b: v2_aff-none-partial, metric: task_map}
  # (3) the coupling study's ordering with the graph: v2 + affordance >= v1 within 0.02 on held-out tasks
  - {name: "(3) v2_aff >= v1 with the graph, complete", a: v2_aff-graph-complete, b: v1-graph-complete, metric: task_map, margin: 0.02}
  - {name: "(3) v2_aff >= v1 with the graph, partial", a: v2_aff-graph-partial, b: v1-graph-partial, metric: task_map, margin: 0.02}
sizes:
  smoke: [trainer=debug, trainer.max_epochs=2, callbacks.plateau.min_epochs=1, callbacks.plateau.patience=2, data.n_instances_per_class=2, data.num_points=256, data.grasps_per_sample=8, data.batch_size=4, data.n_views=1, model.width=4]
  cpu: [trainer=cpu, trainer.max_epochs=24, callbacks.plateau.min_epochs=14, data.n_instances_per_class=24, data.val_fraction=0.2, data.num_points=512, data.n_views=1, data.batch_size=8, model.width=16]
  full: [trainer=gpu, trainer.max_epochs=60, callbacks.plateau.min_epochs=30, data.n_instances_per_class=24, data.val_fraction=0.2, data.n_views=1, data.batch_size=16, model.width=32]
