# python -m seqdeepipc.study.trees_cells sweep_dir=DIR [seed=0] [n_boot=N] [level=0.95]
# The keys, their types and defaults: seqdeepipc.study.trees_cells.TreesCellsConfig.
defaults:
  - study.trees_cells_schema
  - plain
  - _self_

hydra:
  help:
    app_name: python -m seqdeepipc.study.trees_cells
    header: |-
      ${hydra.help.app_name}: the no-camera trees (gradient-boosted trees on [rp1, rp2, speed, command]) as
      rows of a finished sweep (sweep_dir=): fitted per K on the training windows of a finished cell's data
      config, scored on its test windows, and every camera cell's gain over them with a route-bootstrap
      interval. Writes <sweep_dir>/trees.md, trees_gain.csv and _trees/trees-K<K>.csv.
