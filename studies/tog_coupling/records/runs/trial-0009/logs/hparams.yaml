coupling: v1
num_tasks: 64
num_classes: 64
embed_dim: 32
graph: learnt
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
object_points: 128
npoints:
- 32
- 8
radii:
- - 0.03
  - 0.06
- - 0.06
  - 0.12
nsamples:
- - 8
  - 16
- - 8
  - 16
head_width: 64
grasp_chunk: 512
