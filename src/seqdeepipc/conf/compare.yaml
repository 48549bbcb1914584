# The comparison tables (Table 3 + Table 2, docs/sweeps.md). One source:
#   python -m seqdeepipc.compare sweep_dir=logs/sweeps/<id>       the jobs' result.json + test_frames.csv
#   python -m seqdeepipc.compare parent_run=<run id>               a sweep's child runs in MLflow
#   python -m seqdeepipc.compare experiment=seqdeepipc ["filter=\"params.variant = 'paper'\""]   MLflow runs
# (experiment=NAME is passed on as logger.experiment_name=NAME: `experiment` is also a config group)
# Output: comparison.{md,tex,csv,png}, models.{md,tex}, stats.csv into the sweep folder (or out_dir=...),
# and as artifacts (comparison/) of the sweep's parent run.
defaults:
  - _self_
  - paths: default
  - logger: mlflow

sweep_dir: null
parent_run: null
parent_run_id: null        # old name of parent_run (still read)
experiment: ${logger.experiment_name}
filter: null               # MLflow search filter (AND only), quoted for Hydra: "filter=\"tags.sweep_id = '<id>'\""
tracking_uri: ${logger.tracking_uri}   # or http://host:5000 (a tracking server)
out_dir: null              # default: the sweep folder, else ${paths.log_dir}/comparisons/<parent run or experiment>
finish_parent: true        # mark the parent run FINISHED after logging the tables to it
# Statistics (from each job's test_frames.csv; see seqdeepipc/compare/analysis.py and seqdeepipc/compare/stats.py)
reference: null   # model:K every row is tested against (paired sign-flip test, Holm per metric); null = the proposed model at K=3
n_boot: 10000              # bootstrap resamples per cell interval
n_perm: 10000              # sign flips per paired test
ci_level: 0.95             # bootstrap interval level
alpha: 0.05                # family-wise error rate of Holm's correction (per metric)
seed: 0                    # seeds the resampling: the same results give the same tables
hydra:
  output_subdir: null
  run:
    dir: ${paths.log_dir}/compare/_runs/${now:%Y%m%d-%H%M%S}-${pid:}   # its log only: the tables go to out_dir
  job:
    name: compare          # the job's name (its log file), as when the command was one module, compare.py
