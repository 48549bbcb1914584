# Where things live. Absolute paths, so MLflow and checkpoints do not depend on the working directory.
root_dir: ${oc.env:SEQDEEPIPC_ROOT,${hydra:runtime.cwd}}
data_dir: ${paths.root_dir}/data
log_dir: ${paths.root_dir}/logs
output_dir: ${hydra:runtime.output_dir}
pretrained_dir: ${paths.root_dir}/weights/pretrained   # the pretraining stage's weights (encoders=stage)
