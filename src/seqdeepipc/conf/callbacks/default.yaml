# Best (lowest unweighted validation total) and last checkpoints, early stopping as the variant says.
# Two ModelCheckpoint callbacks: Lightning 2.6 writes `save_last` only on an epoch whose monitored
# value improved, so a run that stops improving would leave an old last.ckpt and `ckpt_path=last` would
# resume from the wrong epoch. The monitor-free one below rewrites last.ckpt after every validation.
model_checkpoint:
  _target_: seqdeepipc.training.callbacks.ResumableCheckpoint   # keeps its best score across ckpt_path=last
  dirpath: ${paths.output_dir}/checkpoints
  filename: best
  monitor: val/total
  mode: min
  save_last: false
  save_top_k: 1
  auto_insert_metric_name: false
last_checkpoint:
  _target_: seqdeepipc.training.callbacks.ResumableCheckpoint
  dirpath: ${paths.output_dir}/checkpoints
  filename: last
  monitor: null
  save_top_k: 1
  enable_version_counter: false
early_stopping:
  _target_: lightning.pytorch.callbacks.EarlyStopping
  monitor: val/total
  mode: min
  patience: ${variant.early_stop_patience}
