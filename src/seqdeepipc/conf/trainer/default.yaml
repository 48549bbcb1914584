_target_: lightning.pytorch.Trainer
default_root_dir: ${paths.output_dir}
accelerator: auto
devices: 1
max_epochs: -1              # the paper trains until early stopping
check_val_every_n_epoch: 1
# Deterministic algorithms wherever torch has them (every op on the CPU: repeatable runs), a warning
# where it has none: on CUDA the backward of bilinear upsampling and adaptive average pooling, which
# every net uses, would otherwise refuse to run (accelerator=auto picks a GPU). No cudnn.benchmark.
deterministic: warn
log_every_n_steps: 10
enable_model_summary: false
num_sanity_val_steps: 0
