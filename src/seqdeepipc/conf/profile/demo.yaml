# @package _global_
# make demo: the quick profile cut to 3 epochs (150 steps), so that data + training + test + export fit
# in 15 minutes on 2 cores. It shows the pipeline end to end; it is not trained long enough to drive.
defaults:
  - quick
  - _self_
trainer:
  max_epochs: 3
