# python -m seqdeepipc.train model=aim_mt seq=3 [seed=1] [variant=authors] [profile=quick] [data.root=...]
defaults:
  - _self_
  - paths: default
  - data: synthetic
  - model: seq_deepipc
  - variant: paper
  - weighting: mgn
  - trainer: default
  - callbacks: default
  - logger: mlflow
  - speed: reference   # the training path (data.clip_windows, compile): reference or fast; the profiles pick
  - profile: paper
  - hydra: default
  - experiment: null

task_name: train
seq: 3             # K, the number of input frames (1, 2 or 3); the last is the current frame
seed: 0
# null: each model's model.net.pretrained; stage: every RGB encoder the authors start from ImageNet starts from
# the pretraining stage's file for data.root and data.input_size (make pretrain); imagenet: from ImageNet
encoders: null
control_dim: 3     # 3 = (x, y, theta) as the released code trains; 4 = (lx, ly, rx, ry), Table 2's counts
train: true
test: true
closed_loop: false  # true: export the best checkpoint and walk it through the synthetic world after the test
closed_loop_overrides: []  # extra overrides for python -m seqdeepipc.closed_loop (e.g. ["episodes=2"])
# How a clip batch (data.clip_windows > 1) scores segmentation and depth: distinct = once per distinct frame;
# per_window = once per window slot (a frame shared by K windows counts K times, the authors' counting).
perception_frames: distinct
ckpt_path: null    # a .ckpt path, or "last" to resume the newest run of this model/K/seed/variant
