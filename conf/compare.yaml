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
# Statistics (from each job's test_frames.csv; see seqdeepipc/compare.py and seqdeepipc/stats.py)
reference: seq_deepipc:3   # model:K every row is tested against (paired sign-flip test, Holm per metric)
n_boot: 10000              # bootstrap resamples per cell interval
n_perm: 10000              # sign flips per paired test
ci_level: 0.95             # bootstrap interval level
alpha: 0.05                # family-wise error rate of Holm's correction (per metric)
seed: 0                    # seeds the resampling: the same results give the same tables
hydra:
  output_subdir: null
  run:
    dir: .
