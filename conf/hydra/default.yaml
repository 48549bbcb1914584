# One folder per run; the run name says what it is, the timestamp + pid keep concurrent runs apart.
run:
  dir: ${paths.log_dir}/runs/${model.name}-K${seq}-s${seed}-${variant.name}/${now:%Y%m%d-%H%M%S}-${oc.env:SEQDEEPIPC_RUN_SUFFIX,${pid:}}
sweep:
  dir: ${paths.log_dir}/sweeps/${oc.env:SEQDEEPIPC_SWEEP_ID,${now:%Y%m%d-%H%M%S}}
  subdir: ${model.name}-K${seq}-s${seed}
job:
  chdir: false
callbacks:
  sweep:
    _target_: seqdeepipc.sweep.SweepCallback
