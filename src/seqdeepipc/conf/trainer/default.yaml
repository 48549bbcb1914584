_target_: lightning.pytorch.Trainer
default_root_dir: ${paths.output_dir}
accelerator: auto
devices: 1
max_epochs: -1              # the paper trains until early stopping
check_val_every_n_epoch: 1
deterministic: true         # no cudnn.benchmark; repeatable runs
log_every_n_steps: 10
enable_model_summary: false
num_sanity_val_steps: 0
