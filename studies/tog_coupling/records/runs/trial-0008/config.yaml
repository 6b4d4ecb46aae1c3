seed: 1
name: tog_v1
runs_root: checkpoints
run_dir: /work/study/sweeps/runs/tog_coupling_cpu/trial-0008
resume: null
ckpt_path: null
ckpt: null
test_best: true
monitor:
  metric: val/instance_map
  mode: max
matmul_precision: null
data:
  _target_: datamodules.tog.TOGDataModule
  _convert_: all
  source: synthetic
  split: instance
  folds: 4
  fold: 0
  views: partial
  num_points: 512
  grasps_per_sample: 32
  batch_size: 8
  num_workers: 0
  seed: 1
  test_seed: 0
  graph: data
  graph_seed: null
  n_instances_per_class: 24
  n_views: 1
  n_surface_points: 2048
  n_incompatible_tasks: 1
  val_fraction: 0.2
  augment:
    rotate_z: 180.0
    jitter: 0.002
    jitter_clip: 0.005
  generator: {}
model:
  _target_: zoo.tog.TOGv1
  _convert_: all
  coupling: v1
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
  embed_dim: 32
  num_tasks: 64
  num_classes: 64
  graph: learnt
  graph_layers: 2
  graph_nodes: 64
  task_blind: false
  coord_scale: 0.05
  gripper_width: 0.08
  gripper_depth: 0.06
  num_points: 512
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
trainer:
  _target_: lightning.pytorch.Trainer
  accelerator: cpu
  devices: 1
  max_epochs: 24
  log_every_n_steps: 10
  deterministic: false
  num_sanity_val_steps: 0
logger:
  csv:
    _target_: zoo.loggers.CSVLogger
    save_dir: /work/study/sweeps/runs/tog_coupling_cpu/trial-0008
    name: logs
    version: ''
    resume_ckpt: null
callbacks:
  model_checkpoint:
    _target_: lightning.pytorch.callbacks.ModelCheckpoint
    dirpath: /work/study/sweeps/runs/tog_coupling_cpu/trial-0008/checkpoints
    filename: best-epoch{epoch:03d}
    auto_insert_metric_name: false
    monitor: val/instance_map
    mode: max
    save_top_k: 1
    save_last: false
  last_checkpoint:
    _target_: lightning.pytorch.callbacks.ModelCheckpoint
    dirpath: /work/study/sweeps/runs/tog_coupling_cpu/trial-0008/checkpoints
    filename: last
    monitor: null
    save_top_k: 1
    enable_version_counter: false
  rich_progress_bar: null
  rng_state:
    _target_: zoo.callbacks.RNGState
  plateau:
    _target_: zoo.callbacks.Plateau
    monitor: val/instance_map
    min_delta: 0.01
    patience: 3
    min_epochs: 14
    trend_window: 5
    lr_fraction: 0.25
    dirpath: /work/study/sweeps/runs/tog_coupling_cpu/trial-0008
  ema:
    _target_: zoo.callbacks.EMA
    decay: 0.99
  precise_bn:
    _target_: zoo.callbacks.PreciseBN
    batches: 100
