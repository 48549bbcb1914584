# Local parallel jobs: hydra/launcher=parallel [hydra.launcher.n_jobs=4]
#
# hydra-joblib-launcher: the jobs of a multirun run in loky worker processes on this machine. The
# workers inherit the environment of the sweep's first process, so the MLflow parent run id
# (SEQDEEPIPC_PARENT_RUN_ID) and the sweep id reach them; in-memory state does not (each job writes its
# own result.json; the tables come from those or from MLflow). Jobs on one GPU share it: keep n_jobs
# small there. Many writers at once: log to a tracking server (docs/sweeps.md).
# The plugin's own config stays available as hydra/launcher=joblib (n_jobs=-1: one job per CPU core).
defaults:
  - joblib          # the plugin's schema: every key is type-checked
  - _self_

n_jobs: 2           # concurrent jobs
timeout: null       # per job, null: none
