# @package _global_
# One named experiment: your data, a model, K and a training budget, chosen with experiment=my_study.
#   python -m seqdeepipc.train hydra.searchpath=[file:///abs/path/to/examples/user_conf] experiment=my_study
defaults:
  - override /data: my_recordings
  - override /model: seq_deepipc
  - override /profile: quick

seq: 3
logger:
  experiment_name: my_study
