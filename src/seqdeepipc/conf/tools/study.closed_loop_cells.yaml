# python -m seqdeepipc.study.closed_loop_cells sweep_dir=DIR [redo=true] [CLOSED-LOOP OVERRIDE ...] (make study-closed-loop)
# The keys, their types and defaults: seqdeepipc.study.closed_loop_cells.CellsConfig.
defaults:
  - study.closed_loop_cells_schema
  - plain
  - _self_

hydra:
  help:
    app_name: python -m seqdeepipc.study.closed_loop_cells
    header: |-
      ${hydra.help.app_name}: the closed-loop score of every finished cell of a sweep (sweep_dir=): each best
      checkpoint exported and walked through the test routes of its data, as closed_loop=true would have at
      the end of the job; the test/cl_* metrics go into the cell's result.json. Cells already scored are
      skipped (redo=true: scored again). Every other key=value argument is a closed-loop override for every
      cell (episodes=10; python -m seqdeepipc.closed_loop --help lists them).
