# Study runs: checkpoints, no progress bar, validation on the weights' moving average (zoo.callbacks.EMA)
# with batch-norm statistics re-estimated for them (zoo.callbacks.PreciseBN), and stop on a plateau of
# the validation metric
# (zoo.callbacks.Plateau: the last `patience` validations span less than `min_delta`, their trend over
# the last `trend_window` rises by less than `min_delta`, and the learning rate is down to `lr_fraction`
# of its start);
# the run directory's convergence.json says whether the run converged or hit max_epochs.
defaults:
  - minimal
plateau:
  _target_: zoo.callbacks.Plateau
  monitor: ${monitor.metric}
  min_delta: 0.01       # 1 point of accuracy
  patience: 3           # validations
  min_epochs: 3         # a run flat at 0 before it starts to learn meets the rule too: set this past that point
  trend_window: 5       # validations whose least-squares trend must rise by less than min_delta (a slow climb is no plateau)
  lr_fraction: 0.25     # no stop while the schedule's learning rate is above this share of its start (null: off)
  dirpath: ${run_dir}
ema:                    # validation, checkpoints and the test on the weights' moving average (zoo.callbacks.EMA); before precise_bn
  _target_: zoo.callbacks.EMA
  decay: 0.99           # per optimiser step: about the last 100 steps
precise_bn:
  _target_: zoo.callbacks.PreciseBN
  batches: 100          # training batches averaged before each validation (0: off)
