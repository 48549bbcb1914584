# python -m seqdeepipc.evaluate ckpt_path=logs/runs/.../checkpoints/best.ckpt [data.root=...]
defaults:
  - _self_
  - paths: default
  - data: synthetic
  - model: seq_deepipc
  - variant: paper
  - weighting: mgn
  - trainer: default
  - callbacks: none
  - logger: mlflow
  - speed: reference   # the profiles pick a training path; the test's own batch follows it
  - profile: paper
  - hydra: default

task_name: evaluate
seq: 3
seed: 0
control_dim: 3
ckpt_path: ???     # required; the model, K and variant are read from the checkpoint itself
probe: null        # blank_camera: test with the camera inputs blanked (seqdeepipc.training.probes);
                   # blank_current: only the newest frame of each window blanked, the older K - 1 kept
