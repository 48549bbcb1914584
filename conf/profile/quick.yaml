# @package _global_
# Sized to finish on a 2-core CPU in minutes on the default synthetic data (a learning check, not a result).
data:
  batch_size: 5
  input_size: [64, 128]
trainer:
  max_epochs: 6
  limit_train_batches: 60
  limit_val_batches: 20
  limit_test_batches: 40   # 200 of the 620 test windows
