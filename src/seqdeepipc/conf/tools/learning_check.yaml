# python -m seqdeepipc.learning_check [models=a,b] [jobs=N] [TRAINING OVERRIDE ...] (make learn)
# The keys, their types and defaults: seqdeepipc.learning_check.LearningCheckConfig.
defaults:
  - learning_check_schema
  - plain
  - _self_

hydra:
  help:
    app_name: python -m seqdeepipc.learning_check
    header: |-
      ${hydra.help.app_name}: train every model (models=, default the study's) with profile=quick and set
      its test metrics beside trivial baselines (mean waypoints / mean control / majority class / mean
      depth) and the no-camera trees; exit status 1 unless every model beats them clearly. jobs=N trains N
      at once. Every other key=value argument is a training override of every run, after the defaults
      seq=1 profile=quick trainer.max_epochs=20 (seq=3 or trainer.max_epochs=5 override them;
      python -m seqdeepipc.train --help lists every key).
