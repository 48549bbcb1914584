# @package _global_
# Sized to finish on a 2-core CPU in minutes on the default synthetic data (a learning check, not a result).
# From scratch (pretrained off) the paper's lr 1e-4 with a plateau patience of 5 epochs barely moves the
# control heads in 500 steps; the quick profile trains 10x faster and halves the lr after one flat epoch.
# Everything else (AdamW, the plateau schedule on the unweighted val total, MGN) is the variant's protocol.
defaults:
  - override /speed: fast   # the fast training path: the same windows seen, each distinct frame encoded once
  - _self_
data:
  batch_size: 5
  input_size: [64, 128]
variant:
  lr: 1.0e-3
  lr_patience: 1
trainer:
  max_epochs: 10
  limit_train_batches: 50
  limit_val_batches: 20
  limit_test_batches: 1.0   # the whole test split: the same windows the trivial baselines are scored on
