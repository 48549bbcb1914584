# python -m seqdeepipc.nets [names=true] [study=true] [option=NAME] [rgb_encoder=true]: the registered models.
# The keys, their types and defaults: seqdeepipc.nets.__main__.NetsConfig.
defaults:
  - nets_schema
  - plain
  - _self_

hydra:
  help:
    app_name: python -m seqdeepipc.nets
    header: |-
      ${hydra.help.app_name}: the registered models, as a table (name, display name, parameters, inputs,
      tasks, study, authors' layouts) or, with names=true, their names comma-separated (the Makefile's
      MODELS: names=true study=true). Filters: study=true (the default study's models), option=NAME (the
      models whose builder takes that option), rgb_encoder=true (a 3-channel RGB encoder: make pretrain).
