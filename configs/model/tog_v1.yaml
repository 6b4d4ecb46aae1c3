# TOG-v1: coupled task-oriented grasp scoring (GraspZoo's GCNGrasp, Murali et al., 2020);
# zoo/tog/v1.py. Each grasp's control points are appended to the cloud and the pair is encoded
# by PointNet++: cost linear in the number of grasps. Sizes train on 2 CPU cores.
# Every default lives in zoo/tog/hparams.py (TOGv1HParams); this file documents them with the
# same nesting (a test checks the two agree).
_target_: zoo.tog.TOGv1
_convert_: all
coupling: v1              # v1 = coupled (this) | v2 = decoupled (model=tog_v2)
width: 16                 # encoder base width w
object_points: 128        # object points kept per view (FPS) before the gripper is appended
npoints: [32, 8]          # SA1 (>= 6: the control points are always centres), SA2 centres
radii: [[0.03, 0.06], [0.06, 0.12]]   # metres
nsamples: [[8, 16], [8, 16]]
head_width: 64
grasp_chunk: 512          # grasps encoded per pass (memory only)
embed_dim: 32
num_tasks: 64
num_classes: 64           # TaskGrasp needs >= 75
graph: data               # data = the dataset's semantic graph (GCNGrasp) | learnt = task-class pairs of training | none
graph_layers: 2
graph_nodes: 64           # rows for the graph's nodes besides the tasks and classes (parts, super-classes)
task_blind: false         # true = zero the task embedding (task-blind baseline)
coord_scale: 0.05
gripper_width: 0.08       # gripper (metres) that turns poses into control points in score()
gripper_depth: 0.06
num_points: ${data.num_points}
score_chunk: 2048
loss:
  pos_weight: 1.0
  class_dropout: 0.1
  graph_dropout: 0.25     # graph=data: train-time share of tasks / classes read from their graph edges alone
optim:
  optimizer: adamw        # adamw | adam
  lr: 1.0e-3
  weight_decay: 1.0e-4
  scheduler: cosine
  min_lr_ratio: 0.01
