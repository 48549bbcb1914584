"""Training and testing: the LightningModule, losses, task weighting, the metric spec, the trivial
baselines, callbacks, checkpoint bundles and their reading, MLflow tracking, figures."""
