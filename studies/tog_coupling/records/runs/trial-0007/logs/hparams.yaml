coupling: v2
num_tasks: 64
num_classes: 64
embed_dim: 32
graph: none
graph_layers: 2
graph_nodes: 64
task_blind: false
num_points: 512
coord_scale: 0.05
gripper_width: 0.08
gripper_depth: 0.06
score_chunk: 2048
loss:
  pos_weight: 1.0
  class_dropout: 0.1
  graph_dropout: 0.25
optim:
  lr: 0.001
  weight_decay: 0.0001
  scheduler: cosine
  min_lr_ratio: 0.01
width: 16
npoints:
- 128
- 32
radii:
- - 0.02
  - 0.05
- - 0.05
  - 0.1
nsamples:
- - 16
  - 32
- - 16
  - 32
knn: 16
contact_width: 32
head_width: 64
affordance:
  weight: 0.5
  sigma: 0.03
  rep_alpha: 0.5
