# python -m seqdeepipc.info [json=true]: what a bug report needs.
# The keys, their types and defaults: seqdeepipc.info.InfoConfig.
defaults:
  - info_schema
  - plain
  - _self_

hydra:
  help:
    app_name: python -m seqdeepipc.info
    header: |-
      ${hydra.help.app_name}: what a bug report needs: versions, CUDA, threads, the git commit, where configs,
      runs and data live (the MLflow store and the data root the configs resolve to). json=true: as JSON.
