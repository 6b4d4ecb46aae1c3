seed: 0
name: gaussian_gcnn
runs_root: checkpoints
run_dir: /work/study/state/runs/angle_bins_seeds/trial-0009
resume: null
ckpt_path: null
ckpt: null
test_best: true
monitor:
  metric: val/acc
  mode: max
matmul_precision: null
data:
  _target_: datamodules.planar.PlanarGraspDataModule
  _convert_: all
  source: synthetic
  input: depth
  image_size: 96
  batch_size: 8
  num_workers: 0
  seed: 0
  test_seed: 0
  n_train: 800
  n_val: 500
  n_test: 500
  augment:
    rotate: 180.0
    scale:
    - 0.9
    - 1.1
    shift: 20.0
  generator:
    min_objects: 2
    max_objects: 6
    shapes:
    - box
    - cylinder
    - ellipse
    - l_shape
    - t_shape
    - stick
    - ring_handle
    - arc
    - arc
    - wire
    - wire
    overlap: 0.35
    debris:
    - 3
    - 12
    noise_std: 0.003
    hole_prob: 0.5
    hole_blobs:
    - 3
    - 12
    tilt: 0.04
    min_gap_px: 1
model:
  _target_: zoo.planar.GaussianGCNN
  _convert_: all
  input_mode: depth
  fast_train: true
  dcn: false
  glff: false
  ggt: true
  scales: 3
  angle_bins: 12
  angle_init: random
  channels: 8
  dropout: 0.0
  targets:
    max_width: 150.0
    band: 0.3333333333333333
    sigma_q: 0.08333333333333333
    sigma_a: 1.0
    sigma_jaw: 1.0
    angle_overlap: max
  loss:
    scale_weights:
    - 1.0
    - 0.5
    - 0.25
    head_weights:
    - 1.0
    - 1.0
    - 1.0
    angle_loss: softmax_ce
    angle_reduction: sum
    angle_pixels: graspable
    positive_weight: 1.0
  decoding:
    quality_sigma: 2.0
    angle_sigma: 2.0
    width_sigma: 1.0
    nms_window: 21
    quality_threshold: 0.2
    jaw_ratio: 0.5
    angle_readout: soft
  optim:
    lr: 0.001
    weight_decay: 0.0
    scheduler: cosine
    min_lr_ratio: 0.01
trainer:
  _target_: lightning.pytorch.Trainer
  accelerator: cpu
  devices: 1
  max_epochs: 40
  log_every_n_steps: 10
  deterministic: false
  num_sanity_val_steps: 0
logger:
  csv:
    _target_: zoo.loggers.CSVLogger
    save_dir: /work/study/state/runs/angle_bins_seeds/trial-0009
    name: logs
    version: ''
    resume_ckpt: null
callbacks:
  model_checkpoint:
    _target_: lightning.pytorch.callbacks.ModelCheckpoint
    dirpath: /work/study/state/runs/angle_bins_seeds/trial-0009/checkpoints
    filename: best-epoch{epoch:03d}
    auto_insert_metric_name: false
    monitor: val/acc
    mode: max
    save_top_k: 1
    save_last: false
  last_checkpoint:
    _target_: lightning.pytorch.callbacks.ModelCheckpoint
    dirpath: /work/study/state/runs/angle_bins_seeds/trial-0009/checkpoints
    filename: last
    monitor: null
    save_top_k: 1
    enable_version_counter: false
  rich_progress_bar: null
  rng_state:
    _target_: zoo.callbacks.RNGState
  plateau:
    _target_: zoo.callbacks.Plateau
    monitor: val/acc
    min_delta: 0.01
    patience: 3
    min_epochs: 20
    dirpath: /work/study/state/runs/angle_bins_seeds/trial-0009
  ema:
    _target_: zoo.callbacks.EMA
    decay: 0.99
  precise_bn:
    _target_: zoo.callbacks.PreciseBN
    batches: 100
