# One folder per run; the run name says what it is, the timestamp + pid keep concurrent runs apart.
run:
  dir: ${paths.log_dir}/runs/${model.name}-K${seq}-s${seed}-${variant.name}/${now:%Y%m%d-%H%M%S}-${oc.env:SEQDEEPIPC_RUN_SUFFIX,${pid:}}
# One folder per sweep: SEQDEEPIPC_SWEEP_ID (python -m seqdeepipc.sweep / make sweep set it), else time + pid
# (two sweeps started in the same second differ). SweepCallback exports the id before any job starts, so
# worker processes of parallel launchers (joblib, submitit) resolve the same folder.
sweep:
  dir: ${paths.log_dir}/sweeps/${oc.env:SEQDEEPIPC_SWEEP_ID,${now:%Y%m%d-%H%M%S}-${pid:}}
  subdir: ${model.name}-K${seq}-s${seed}
job:
  chdir: false
callbacks:
  sweep:
    _target_: seqdeepipc.sweeping.callback.SweepCallback
    # options of the tables built at the end; null = conf/compare.yaml's value.
    # e.g. hydra.callbacks.sweep.compare.n_boot=1000 hydra.callbacks.sweep.compare.reference=MODEL:K
    compare:
      reference: null
      n_boot: null
      n_perm: null
      ci_level: null
      alpha: null
      seed: null
