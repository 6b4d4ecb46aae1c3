# A few batches of everything: checks that a configuration runs end to end.
defaults:
  - cpu
max_epochs: 1
limit_train_batches: 2
limit_val_batches: 1
limit_test_batches: 1
log_every_n_steps: 1
