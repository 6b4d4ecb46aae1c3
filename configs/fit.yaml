# Composition for `zoo fit` and `zoo test`. Override anything on the command line:
#   python -m zoo fit model=ggcnn2 data.batch_size=16 trainer.max_epochs=5
defaults:
  - _self_              # first, so that experiment files (e.g. their `name`) override these values
  - data: synthetic_planar
  - model: ggcnn
  - trainer: cpu
  - logger: csv
  - callbacks: default
  - experiment: null

seed: 0
name: null              # run name; defaults to the model's config name
runs_root: checkpoints  # each run gets <runs_root>/<name>/<timestamp>/
run_dir: null           # set to pin the run directory
resume: null            # fit: resume the run in this directory from its checkpoints/last.ckpt, with its own config
ckpt_path: null         # fit: resume from this checkpoint (in RUN/checkpoints/: as resume=RUN, from that file)
ckpt: null              # test: checkpoint to evaluate
test_best: false        # fit: then test the best checkpoint (by monitor.metric on validation): test_metrics.json, test_items.csv
monitor:
  metric: val/acc       # what the best checkpoint is chosen by
  mode: max
matmul_precision: null  # highest | high | medium (torch.set_float32_matmul_precision)
