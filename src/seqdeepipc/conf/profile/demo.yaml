# @package _global_
# make demo: the quick profile (its fast training path) for 8 epochs of 50 batches, so that install + data +
# training + test + baselines + export fit in 15 minutes on 2 cores (docs/performance.md).
defaults:
  - quick
  - _self_
trainer:
  max_epochs: 8
