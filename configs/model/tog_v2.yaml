# TOG-v2: decoupled task-oriented grasp scoring + affordance head (GraspZoo's GCNGrasp-VP,
# Tong et al., 2026); zoo/tog/v2.py. The view is encoded once; grasps are scored by kNN contact
# queries around their six control points. Sizes train on 2 CPU cores (raise width for a GPU).
# Every default lives in zoo/tog/hparams.py (TOGv2HParams); this file documents them with the
# same nesting (a test checks the two agree).
_target_: zoo.tog.TOGv2
_convert_: all            # lists arrive as plain Python lists (checkpoints hold plain values)
coupling: v2              # v1 = coupled (per-grasp PointNet++ pass, model=tog_v1) | v2 = decoupled (this)
width: 16                 # encoder base width w (SA1 [w,w,2w], SA2 [2w,2w,4w], SA3 [4w,8w])
npoints: [128, 32]        # SA1, SA2 centres
radii: [[0.02, 0.05], [0.05, 0.10]]   # metres, one per scale (multi-scale grouping)
nsamples: [[16, 32], [16, 32]]
knn: 16                   # neighbours gathered around each control point
contact_width: 32         # control-point MLP width
head_width: 64
embed_dim: 32             # task / class embedding width
num_tasks: 64             # embedding capacity (checked against data vocab)
num_classes: 64           # TaskGrasp needs >= 75
graph: data               # data = the dataset's semantic graph (GCNGrasp) | learnt = task-class pairs of training | none
graph_layers: 2
graph_nodes: 64           # rows for the graph's nodes besides the tasks and classes (parts, super-classes)
task_blind: false         # true = zero the task embedding (task-blind baseline)
coord_scale: 0.05         # metres seen by the networks as 1
gripper_width: 0.08       # gripper (metres) that turns poses into control points in score()
gripper_depth: 0.06
num_points: ${data.num_points}
score_chunk: 2048         # grasps per pass in score() (memory only)
loss:
  pos_weight: 1.0
  class_dropout: 0.1      # train-time share of classes replaced by "unknown" (score() without a class)
  graph_dropout: 0.25     # graph=data: train-time share of tasks / classes read from their graph edges alone
affordance:
  weight: 0.5             # lambda of the affordance loss; 0 disables it
  sigma: 0.03             # metres, Gaussian target around the representative point
  rep_alpha: 0.5          # representative point: argmax -|p - c+| + alpha |p - c-|, alpha in [0, 1)
optim:
  optimizer: adamw        # adamw | adam
  lr: 1.0e-3
  weight_decay: 1.0e-4
  scheduler: cosine       # cosine | constant (cosine over all optimiser steps)
  min_lr_ratio: 0.01
