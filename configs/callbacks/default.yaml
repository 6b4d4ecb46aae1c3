model_checkpoint:       # the best checkpoint by ${monitor.metric}
  _target_: lightning.pytorch.callbacks.ModelCheckpoint
  dirpath: ${run_dir}/checkpoints
  filename: best-epoch{epoch:03d}
  auto_insert_metric_name: false
  monitor: ${monitor.metric}
  mode: ${monitor.mode}
  save_top_k: 1
  save_last: false
last_checkpoint:        # last.ckpt after every epoch, whether or not the metric improved (resume from it)
  _target_: lightning.pytorch.callbacks.ModelCheckpoint
  dirpath: ${run_dir}/checkpoints
  filename: last
  monitor: null
  save_top_k: 1
  enable_version_counter: false
rich_progress_bar:
  _target_: lightning.pytorch.callbacks.RichProgressBar
rng_state:              # RNG states in checkpoints: a resumed run continues exactly
  _target_: zoo.callbacks.RNGState
