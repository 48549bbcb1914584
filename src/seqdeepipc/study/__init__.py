"""Studies beyond the comparison's tables: a finished sweep's cells on other test sets
(:mod:`.test_sets`) and in the closed loop (:mod:`.closed_loop_cells`), and the scene probe
(:mod:`.scene_probe`). Running and resuming the sweep is :mod:`seqdeepipc.sweeping`; the tables and their
statistics are :mod:`seqdeepipc.compare`."""
