# python -m seqdeepipc.data.check root=ROOT [stats=true] [quick=true | full=true] [workers=N]
# The keys, their types and defaults: seqdeepipc.data.check.CheckConfig.
defaults:
  - data.check_schema
  - plain
  - _self_

hydra:
  help:
    app_name: python -m seqdeepipc.data.check
    header: |-
      ${hydra.help.app_name}: validate a dataset root (root=, the folder of train_routes/, val_routes/,
      test_routes/) and report every problem at once. Default: the metadata, every route-point list and meta
      file, every rgb / cloud / seg file decoded; quick=true: meta and file presence only; full=true: also
      every K=3 window through the Dataset; stats=true: routes, frames, windows, classes, control ranges.
      Exit status 0 when the root is usable for training, 1 with the report otherwise.
