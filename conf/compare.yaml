# python -m seqdeepipc.compare sweep_dir=logs/sweeps/<id>            (from the jobs' result.json files)
# python -m seqdeepipc.compare experiment=seqdeepipc filter="params.variant = 'paper'"   (from MLflow)
defaults:
  - _self_
  - paths: default
  - logger: mlflow

sweep_dir: null
experiment: ${logger.experiment_name}
filter: null
parent_run_id: null
tracking_uri: ${logger.tracking_uri}
out_dir: null
hydra:
  output_subdir: null
  run:
    dir: .
