# Best (lowest unweighted validation total) and last checkpoints, early stopping as the variant says.
model_checkpoint:
  _target_: lightning.pytorch.callbacks.ModelCheckpoint
  dirpath: ${paths.output_dir}/checkpoints
  filename: best
  monitor: val/total
  mode: min
  save_last: true
  save_top_k: 1
  auto_insert_metric_name: false
early_stopping:
  _target_: lightning.pytorch.callbacks.EarlyStopping
  monitor: val/total
  mode: min
  patience: ${variant.early_stop_patience}
