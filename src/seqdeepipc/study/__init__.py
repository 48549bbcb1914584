"""The comparison study's machinery: resuming a sweep, GPU slots for parallel jobs, a sweep's cells on other
test sets and in the closed loop, the scene probe, and the command that prints links into the MLflow UI.
The statistics are :mod:`seqdeepipc.compare.stats`."""
