# checkpoints only, no progress bar (tests, batch jobs)
defaults:
  - default
rich_progress_bar: null
