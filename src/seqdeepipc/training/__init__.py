"""Training and testing: the LightningModule and what builds it from a config, losses, task weighting, the
metric spec, the trivial baselines, callbacks, MLflow tracking and links into its UI, the learning check's
figure. Checkpoints are read in :mod:`seqdeepipc.nets` (``checkpoint_io``, ``bundle``)."""
