# @package _global_
# For tests: a couple of tiny batches end to end.
data:
  batch_size: 2
  num_workers: 0
  input_size: [32, 64]
trainer:
  max_epochs: 1
  limit_train_batches: 2
  limit_val_batches: 1
  limit_test_batches: 2
  log_every_n_steps: 1
  enable_progress_bar: false
logger:
  figures: 1
