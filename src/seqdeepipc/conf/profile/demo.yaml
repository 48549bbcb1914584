# @package _global_
# make demo: the quick profile cut to 2 epochs (100 steps), so that install + data + training + test + export
# fit in 15 minutes on 2 cores. It shows the pipeline end to end; it is not trained long enough to drive.
defaults:
  - quick
  - _self_
trainer:
  max_epochs: 2
