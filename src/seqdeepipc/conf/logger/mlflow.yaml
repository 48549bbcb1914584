# MLflow by default, in a SQLite store (MLflow >= 3.13 refuses the folder store) with an absolute
# artifact root. For a server: logger.tracking_uri=http://host:5000
experiment_name: seqdeepipc
run_name: ${model.name}-K${seq}-s${seed}-${variant.name}
tracking_uri: sqlite:///${paths.log_dir}/mlflow/mlflow.db
artifact_location: ${paths.log_dir}/mlflow/artifacts
parent_run_id: ${oc.env:SEQDEEPIPC_PARENT_RUN_ID,null}
figures: 4          # qualitative test figures (paper Fig. 5 style) logged per run
