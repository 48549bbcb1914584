"""Studies beyond the comparison's tables: a finished sweep's cells on other test sets
(:mod:`.test_sets`) and in the closed loop (:mod:`.closed_loop_cells`), the scene probe
(:mod:`.scene_probe`) and the reader of a perfect segmentation (:mod:`.label_reader`). Running and
resuming the sweep is :mod:`seqdeepipc.sweeping`; the tables and their statistics are
:mod:`seqdeepipc.compare`."""
