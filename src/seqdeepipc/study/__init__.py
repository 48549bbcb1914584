"""The comparison study's machinery: bootstrap intervals and paired tests, resuming a sweep, GPU slots
for parallel jobs, links into the MLflow UI."""
