# No MLflow: metrics stay in the run folder (metrics.json, test_frames.csv).
tracking_uri: null
