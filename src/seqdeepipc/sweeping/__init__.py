"""The sweep's machinery beneath ``python -m seqdeepipc.sweep``: :mod:`.resume` (the record a sweep leaves
and running only what it is missing) and :mod:`.gpu_slots` (several jobs per GPU, one GPU per job, for
``hydra/launcher=gpus``)."""
