# Local parallel jobs: hydra/launcher=joblib [hydra.launcher.n_jobs=4]
#
# hydra-joblib-launcher runs the jobs of a multirun in loky worker processes on this machine. This file
# replaces the plugin's config of the same name (a config cannot extend one of its own name), so it lists
# every key the launcher reads. The workers inherit the environment of the sweep's first process, so the
# MLflow parent run id (SEQDEEPIPC_PARENT_RUN_ID) reaches them; in-memory state does not (each job writes
# its own result.json, and the tables are built from those or from MLflow).
# Jobs on one GPU share it: keep n_jobs small there, or use it for CPU runs.
_target_: hydra_plugins.hydra_joblib_launcher.joblib_launcher.JoblibLauncher
n_jobs: 2               # concurrent jobs (-1: one per CPU core)
backend: null           # null: loky processes
prefer: processes
require: null
verbose: 0
timeout: null           # per job, null: none
pre_dispatch: 2*n_jobs
batch_size: auto
temp_folder: null
max_nbytes: null
mmap_mode: r
